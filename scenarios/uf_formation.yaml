# The paper's formation simulation (Kan, Shea and Dixon, "Formation Control"):
# 20 single integrators form the letters "UF" among static point obstacles,
# keeping the graph connected and avoiding collisions, using only what each
# agent's range sensor sees.
#
# From the paper: R = 10 m, R_c = R_s = 2 m, alpha = 1.5, delta_1 = delta_2 = 0.4 m,
# 50 s at a step of 0.1 s, a connected random start containing the desired graph.
#
# Not in the paper, chosen here:
# - The shape: the letters on a 0.8 m grid (U: 11 agents, F: 9, 1.2 m apart).
#   Desired edges join agents closer than 1.25 m in the shape (28 edges, every
#   one shorter than R_c - delta_2 = 1.6 m, so b_ij = 1 at the goal). The
#   desired graph's Laplacian has lambda_2 = 0.109 and lambda_max = 6.77.
# - gain K = 1.0. Near the formation phi ~ gamma / beta^(1/alpha) with beta = 1,
#   so u = -2K L e: forward Euler is stable while 2 K dt lambda_max < 2, i.e.
#   K < 1.48 at dt = 0.1; K = 1.0 gives 2 K dt lambda_max = 1.35 and the slowest
#   mode decays as exp(-2 K lambda_2 t) = exp(-0.22 t), fast enough for a final
#   error (sum of squared edge errors) far below 1e-3 within 50 s. K = 0.5
#   does not get there in 50 s; K = 1.4 is faster but rings at lambda_max.
# - The start: the shape rotated at random, shrunk to 0.8, with N(0, 0.25 m)
#   noise per agent, shifted to (-3, -2); redrawn until every desired edge is
#   shorter than 1.6 m and every pair is farther than delta_1
#   (`python scenarios/make_uf_start.py 0` prints it). The obstacles sit
#   on the way from the start to where the formation settles.
name: uf_formation
seed: 0
time:
  dt: 0.1
  duration: 50.0
  realtime: 0
world:
  workspace_radius: 10.0
  sensing_radius: 2.0
  obstacles: [[-1.0, 0.5], [1.0, -1.5], [0.0, 2.5], [2.5, 0.8], [-2.5, 2.0]]
task:
  kind: formation
  alpha: 1.5
  gain: 1.0
  collision_buffer: 0.4
  connectivity_buffer: 0.4
  tolerance: 0.001
  shape:
    u0: [0.00, 0.00]
    u1: [0.80, 0.00]
    u2: [1.60, 0.00]
    u3: [0.00, 0.80]
    u4: [0.00, 1.60]
    u5: [0.00, 2.40]
    u6: [0.00, 3.20]
    u7: [1.60, 0.80]
    u8: [1.60, 1.60]
    u9: [1.60, 2.40]
    u10: [1.60, 3.20]
    f0: [2.80, 0.00]
    f1: [2.80, 0.80]
    f2: [2.80, 1.60]
    f3: [2.80, 2.40]
    f4: [2.80, 3.20]
    f5: [3.60, 3.20]
    f6: [4.40, 3.20]
    f7: [3.60, 1.60]
    f8: [4.40, 1.60]
  edges: [
    [u0, u1], [u0, u3], [u1, u2], [u1, u3], [u1, u7], [u2, u7],
    [u2, f0], [u3, u4], [u4, u5], [u5, u6], [u7, u8], [u7, f1],
    [u8, u9], [u8, f2], [u9, u10], [u9, f3], [u10, f4], [f0, f1],
    [f1, f2], [f1, f7], [f2, f3], [f2, f7], [f3, f4], [f3, f5],
    [f3, f7], [f4, f5], [f5, f6], [f7, f8]
  ]
# Used only by `tether sweep` (random starts per seed) and for agents without a start.
placement: {kind: random, center: [-1.0, -0.5], radius: 3.5}
agents:
  - {id: u0, dynamics: single_integrator, start: [-2.0983, -3.5351]}
  - {id: u1, dynamics: single_integrator, start: [-1.7188, -3.2040]}
  - {id: u2, dynamics: single_integrator, start: [-1.5293, -2.1309]}
  - {id: u3, dynamics: single_integrator, start: [-2.8133, -3.7917]}
  - {id: u4, dynamics: single_integrator, start: [-2.9366, -3.3640]}
  - {id: u5, dynamics: single_integrator, start: [-3.7481, -3.1560]}
  - {id: u6, dynamics: single_integrator, start: [-4.7095, -3.7193]}
  - {id: u7, dynamics: single_integrator, start: [-2.5620, -2.3450]}
  - {id: u8, dynamics: single_integrator, start: [-3.1770, -2.4004]}
  - {id: u9, dynamics: single_integrator, start: [-3.8544, -2.3366]}
  - {id: u10, dynamics: single_integrator, start: [-4.4944, -1.9925]}
  - {id: f0, dynamics: single_integrator, start: [-1.3684, -1.6440]}
  - {id: f1, dynamics: single_integrator, start: [-2.2516, -1.5720]}
  - {id: f2, dynamics: single_integrator, start: [-2.6995, -1.3074]}
  - {id: f3, dynamics: single_integrator, start: [-3.0664, -1.5064]}
  - {id: f4, dynamics: single_integrator, start: [-4.0069, -1.0245]}
  - {id: f5, dynamics: single_integrator, start: [-4.0905, -0.3570]}
  - {id: f6, dynamics: single_integrator, start: [-4.2629, 0.6594]}
  - {id: f7, dynamics: single_integrator, start: [-3.0708, -0.4671]}
  - {id: f8, dynamics: single_integrator, start: [-2.9184, 0.2232]}

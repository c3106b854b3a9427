# The paper's rendezvous (scenarios/unicycle_rendezvous.yaml, the same starts), every
# robot on the shared policy learned by examples/learning/train.py (docs/learning.md):
#   tether run examples/learning/policy.yaml            (from the repository root)
name: learned_rendezvous
seed: 1
time:
  dt: 0.1
  duration: 100.0
  realtime: 0
world:
  workspace_radius: 5.0
  sensing_radius: 2.0
  obstacles: []
task:
  kind: rendezvous
  goal: [0.0, 0.0]
  goal_heading: 0.0
  informed: [r0]
  alpha: 1.2
  epsilon: 0.1
  gain_linear: 1.0
  gain_angular: 2.0
  collision_buffer: 0.4
  connectivity_buffer: 0.4
  tolerance: 0.05
  heading_mode: paper
  # The policy trained by examples/learning/train.py (its observation and action are in
  # the file); the path is relative to the directory tether run is started from.
  controller: {use: policy, params: {path: examples/learning/result/policy.npz}}
# Used only by `tether sweep` (random starts per seed) and for agents without a start.
placement: {kind: random, center: [0.0, 0.0], radius: 4.0}
agents:
  - {id: r0, dynamics: unicycle, start: [2.6798, 1.7390, -2.1958]}
  - {id: r1, dynamics: unicycle, start: [1.2339, 0.6234, -0.1118]}
  - {id: r2, dynamics: unicycle, start: [2.1259, 2.3342, 2.4801]}
  - {id: r3, dynamics: unicycle, start: [2.5815, 1.2829, -0.4856]}
  - {id: r4, dynamics: unicycle, start: [1.0927, 2.1408, 0.5624]}
  - {id: r5, dynamics: unicycle, start: [2.5083, 2.9192, -2.9877]}

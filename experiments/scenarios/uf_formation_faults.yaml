name: uf_formation_faults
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
# Experiment 2's faults (experiments/faults.yaml sets their probability and ticks).
faults:
  - {kind: drop_messages, agent: u5, channel: sensor, probability: 0.5, from: 0.0, to: 50.0}
  - {kind: delay, agent: u5, ticks: 3, from: 0.0, to: 50.0}

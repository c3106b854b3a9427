# Formation control of six double integrators (tether_examples' damped-formation law:
# u_i = -k_p sum_j (p_i - p_j - c_ij) - k_d v_i, docs/controllers.md): a hexagon of side
# 1 m from a scattered start, some agents already moving. Needs the example package
# (pip install -e examples/controllers). docs/dynamics.md has the plant.
name: double-integrator-formation
seed: 5
time: {dt: 0.05, duration: 30.0}
world:
  workspace_radius: 10.0
  sensing_radius: 2.5
task:
  kind: formation
  shape:
    d0: [1.0, 0.0]
    d1: [0.5, 0.866]
    d2: [-0.5, 0.866]
    d3: [-1.0, 0.0]
    d4: [-0.5, -0.866]
    d5: [0.5, -0.866]
  edges: [[d0, d1], [d1, d2], [d2, d3], [d3, d4], [d4, d5], [d5, d0], [d0, d3], [d1, d4]]
  collision_buffer: 0.2
  connectivity_buffer: 0.3
  tolerance: 1.0e-3
  controller: {use: damped-formation, params: {k_p: 1.0, k_d: 2.0, max_accel: 2.0}}
plants:
  point: {use: double_integrator, params: {max_accel: 2.0}}
agents:
  - {id: d0, dynamics: point, start: [0.3, 0.2], start_state: {vx: 0.4, vy: -0.2}}
  - {id: d1, dynamics: point, start: [-0.4, 0.9]}
  - {id: d2, dynamics: point, start: [-1.1, 0.1], start_state: {vy: 0.5}}
  - {id: d3, dynamics: point, start: [-0.6, -0.8]}
  - {id: d4, dynamics: point, start: [0.5, -0.7], start_state: {vx: -0.3}}
  - {id: d5, dynamics: point, start: [1.1, 0.0]}

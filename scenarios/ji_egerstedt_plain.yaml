# scenarios/ji_egerstedt.yaml with tension: false: plain nearest-neighbour consensus,
# u_i = -gain sum_j (x_i - x_j) over every sensed neighbour, the law Ji and Egerstedt
# improve on. From the same start it loses the edge a6-a7 at 1.3 s and ends in two groups
# (docs/controllers.md has the numbers).
name: ji_egerstedt_plain
seed: 0
time: {dt: 0.1, duration: 10.0}
world: {workspace_radius: 8.0, sensing_radius: 2.0, obstacles: []}
task:
  kind: free
  collision_buffer: 0.2      # random placement, and the size of agents in the recorder
  connectivity_buffer: 0.2   # the recorder draws edges longer than 2.0 - 0.2 m orange
  controller:
    use: ji-egerstedt
    params: {gain: 1.0, margin: 0.2, hysteresis: 0.1, max_speed: 1.0, tension: false}
placement: {kind: random, center: [0.0, 0.0], radius: 3.0}
agents:
  - {id: a0, dynamics: single_integrator, start: [-4.4, 0.3]}
  - {id: a1, dynamics: single_integrator, start: [-2.7, 0.0]}
  - {id: a2, dynamics: single_integrator, start: [-1.4, 0.7]}
  - {id: a3, dynamics: single_integrator, start: [-1.3, -0.6]}
  - {id: a4, dynamics: single_integrator, start: [-0.6, 0.1]}
  - {id: a5, dynamics: single_integrator, start: [-0.7, -1.2]}
  - {id: a6, dynamics: single_integrator, start: [0.9, 0.2]}
  - {id: a7, dynamics: single_integrator, start: [2.5, 0.7]}
  - {id: a8, dynamics: single_integrator, start: [2.6, -1.0]}
  - {id: a9, dynamics: single_integrator, start: [4.2, -0.6]}

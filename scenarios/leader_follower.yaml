# Leader-follower of unicycles with connectivity maintenance: the `leader-follower`
# controller of the example package examples/controllers (`pip install -e
# examples/controllers`; docs/controllers.md). The informed robot l0 (its sensor reads its
# own position) drives to the goal; the six followers keep the links they start with by
# an edge tension after Ji and Egerstedt, keep 0.6 m apart, and everyone adds seeded
# exploration noise (0.05 m/s per axis) from its own agent.rng: a stochastic controller
# whose runs are all the same, distributed or in process, bit for bit.
#
# A free task: no built-in goal, so metrics.json has the generic quantities only.
name: leader_follower
seed: 7
time: {dt: 0.1, duration: 40.0}
world: {workspace_radius: 8.0, sensing_radius: 2.0, obstacles: []}
task:
  kind: free
  informed: [l0]
  collision_buffer: 0.2      # random placement, and the size of agents in the recorder
  connectivity_buffer: 0.2   # the recorder draws edges longer than 2.0 - 0.2 m orange
  controller:
    use: leader-follower
    params: {goal: [3.0, 2.0], leader_speed: 0.3, max_speed: 0.6, noise: 0.05}
agents:
  - {id: l0, dynamics: unicycle, start: [-2.0, -1.0, 0.5]}
  - {id: f1, dynamics: unicycle, start: [-3.2, -0.6, 0.0]}
  - {id: f2, dynamics: unicycle, start: [-2.8, -2.2, 1.0]}
  - {id: f3, dynamics: unicycle, start: [-4.3, -1.5, -0.5]}
  - {id: f4, dynamics: unicycle, start: [-3.6, 0.6, 2.0]}
  - {id: f5, dynamics: unicycle, start: [-4.0, -2.9, 0.3]}
  - {id: f6, dynamics: unicycle, start: [-5.2, -0.3, -1.0]}

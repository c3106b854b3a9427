# Connectivity-preserving consensus rendezvous of single integrators after Ji and
# Egerstedt, 2007 ("Distributed coordination control of multiagent systems while
# preserving connectedness", IEEE T-RO): the `ji-egerstedt` controller of the example
# package examples/controllers (`pip install -e examples/controllers`; the law and the
# measured results are in docs/controllers.md).
#
# A free task: no built-in goal, so metrics.json has the generic quantities only
# (connectivity, Fiedler value, distances), no final error or convergence.
#
# The start: ten agents in a chain of clusters, 8.6 m across, with links up to 1.73 m
# long and no pair between 1.73 m and 2.0 m (= sensing radius), so that the graph the
# law keeps (every neighbour closer than Delta = 2.0 - margin = 1.8 m) is the whole
# proximity graph. Plain nearest-neighbour consensus (scenarios/ji_egerstedt_plain.yaml,
# the same with `tension: false`) splits this group in two; the edge tension keeps it
# connected and brings everyone to one point.
name: ji_egerstedt
seed: 0
time: {dt: 0.1, duration: 10.0}
world: {workspace_radius: 8.0, sensing_radius: 2.0, obstacles: []}
task:
  kind: free
  collision_buffer: 0.2      # random placement, and the size of agents in the recorder
  connectivity_buffer: 0.2   # the recorder draws edges longer than 2.0 - 0.2 m orange
  controller:
    use: ji-egerstedt
    params: {gain: 1.0, margin: 0.2, hysteresis: 0.1, max_speed: 1.0}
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

# Flooding (examples/controllers, `flood`): the informed robot f0 at one end of a chain of
# twelve agents 1.5 m apart (sensing and communication radius 2 m) knows the goal; the
# others learn it over neighbour messages, one hop a tick: f11 knows it at tick 11, the
# chain's hop diameter. Nobody moves. `pip install -e examples/controllers` registers flood.
name: flood_chain
seed: 0
time: {dt: 0.1, duration: 2.0}
world: {workspace_radius: 12.0, sensing_radius: 2.0, obstacles: []}
task:
  kind: free
  informed: [f0]
  controller: {use: flood, params: {goal: [8.0, 0.0]}}
agents:
  - {id: f0, dynamics: single_integrator, start: [-8.25, 0.0]}
  - {id: f1, dynamics: single_integrator, start: [-6.75, 0.0]}
  - {id: f2, dynamics: single_integrator, start: [-5.25, 0.0]}
  - {id: f3, dynamics: single_integrator, start: [-3.75, 0.0]}
  - {id: f4, dynamics: single_integrator, start: [-2.25, 0.0]}
  - {id: f5, dynamics: single_integrator, start: [-0.75, 0.0]}
  - {id: f6, dynamics: single_integrator, start: [0.75, 0.0]}
  - {id: f7, dynamics: single_integrator, start: [2.25, 0.0]}
  - {id: f8, dynamics: single_integrator, start: [3.75, 0.0]}
  - {id: f9, dynamics: single_integrator, start: [5.25, 0.0]}
  - {id: f10, dynamics: single_integrator, start: [6.75, 0.0]}
  - {id: f11, dynamics: single_integrator, start: [8.25, 0.0]}

# Parses, but breaks four cross-field rules at once.
name: several
time: {dt: 0.1, duration: 5.0}
world: {workspace_radius: 10.0, sensing_radius: 2.0}
task:
  kind: formation
  shape: {a0: [0.0, 0.0], a1: [1.0, 0.0]}
  edges: [[a0, a1], [a1, ghost]]
agents:
  - {id: a0, dynamics: single_integrator, start: [0.0, 0.0]}
  - {id: a1, dynamics: unicycle, start: [12.0, 0.0, 0.0]}

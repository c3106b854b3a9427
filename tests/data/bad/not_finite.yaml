name: not-finite
time: {dt: .nan, duration: 5.0}
world: {workspace_radius: .inf, sensing_radius: 2.0, obstacles: [[0.0, -.inf]]}
task: {kind: rendezvous, informed: [r0]}
agents:
  - {id: r0, dynamics: unicycle, start: [0.0, 0.0, .nan]}

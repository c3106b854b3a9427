name: typos
colour: blue
time: {dt: 0.1, durration: 5.0}
world: {workspace_radius: 10.0, sensing_radius: 2.0, obstacle: []}
task: {kind: rendezvous, informed: [r0], gain: 1.0}
agents:
  - {id: r0, dynamics: unicycle, start: [0.0, 0.0, 0.0], speed: 1.0}

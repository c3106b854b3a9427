name: broken
time:
  dt: 0.1
  duration: [50.0
world: {workspace_radius: 10.0}

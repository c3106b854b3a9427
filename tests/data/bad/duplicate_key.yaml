name: dup
time:
  dt: 0.1
  duration: 5.0
  dt: 0.2

# Experiment 1, discretisation: uf_formation's success over the gain K x the step dt.
# The paper's guarantees are for the continuous gradient flow; Tether steps with forward
# Euler, stable near the formation while 2 K dt lambda_max < 2 (lambda_max = 6.77 for the
# desired graph: K dt < 0.148, scenarios/uf_formation.yaml's header).
name: gain-dt
scenario: ../scenarios/uf_formation.yaml
mode: inprocess
seeds: {first: 0, count: 20}   # the issue's 20 per cell (raise it and rerun: only the new seeds run)
grid:
  task.gain: [0.5, 1.0, 1.5, 2.0, 3.0]
  time.dt: [0.05, 0.1, 0.125, 0.2]

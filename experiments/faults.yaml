# Experiment 2, faults: uf_formation with agent u5's sensor messages dropped with a
# probability, and its readings delayed by some ticks, for the whole run.
name: faults
scenario: scenarios/uf_formation_faults.yaml
mode: inprocess
seeds: {first: 0, count: 20}
grid:
  faults[0].probability: [0.0, 0.25, 0.5, 0.75, 0.9]
  faults[1].ticks: [1, 3, 6, 12]

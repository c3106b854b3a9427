# A mixed team: eight single integrators s0..s7 run the paper's formation law (the
# default of a formation task: a 2 x 4 grid, 1 m apart, ten desired edges), and two
# escorts e0, e1 run a user's law instead, named by `agents[i].controller`: the
# `leader-follower` controller of the example package (`pip install -e
# examples/controllers`), here with no leader (a formation task informs no one), so both
# only follow: they keep their initial links to the formation and 0.6 m from everyone.
#
# Every agent of a formation task needs a place in the shape; the escorts' places are
# in no desired edge, so they take no part in the formation's error (the sum of squared
# errors over the desired edges) and their law never reads them.
name: mixed_team
seed: 0
time: {dt: 0.1, duration: 20.0}
world: {workspace_radius: 8.0, sensing_radius: 2.0, obstacles: []}
task:
  kind: formation
  alpha: 1.5
  gain: 1.0
  collision_buffer: 0.4
  connectivity_buffer: 0.4
  tolerance: 0.001
  shape:
    s0: [0.0, 0.0]
    s1: [1.0, 0.0]
    s2: [2.0, 0.0]
    s3: [3.0, 0.0]
    s4: [0.0, 1.0]
    s5: [1.0, 1.0]
    s6: [2.0, 1.0]
    s7: [3.0, 1.0]
    e0: [-1.5, 0.5]   # unused: in no desired edge
    e1: [4.5, 0.5]
  edges: [[s0, s1], [s1, s2], [s2, s3], [s4, s5], [s5, s6], [s6, s7],
          [s0, s4], [s1, s5], [s2, s6], [s3, s7]]
agents:
  - {id: s0, dynamics: single_integrator, start: [-2.194, -3.383]}
  - {id: s1, dynamics: single_integrator, start: [-2.097, -2.417]}
  - {id: s2, dynamics: single_integrator, start: [-1.888, -1.696]}
  - {id: s3, dynamics: single_integrator, start: [-1.782, -1.03]}
  - {id: s4, dynamics: single_integrator, start: [-3.298, -2.161]}
  - {id: s5, dynamics: single_integrator, start: [-2.794, -2.044]}
  - {id: s6, dynamics: single_integrator, start: [-2.53, -1.423]}
  - {id: s7, dynamics: single_integrator, start: [-2.306, -0.713]}
  - {id: e0, dynamics: single_integrator, start: [-1.294, -3.683],
     controller: {use: leader-follower, params: {noise: 0.02}}}
  - {id: e1, dynamics: single_integrator, start: [-3.206, -0.413],
     controller: {use: leader-follower, params: {noise: 0.02}}}

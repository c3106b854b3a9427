# A 7 x 7 grid formation of 49 single integrators (bench/scenarios.py's) in which every
# agent runs `lambda2-formation` (examples/controllers: `pip install -e examples/controllers`):
# the paper's formation law, and its own estimate of the team's lambda_2 over neighbour
# messages (Yang et al.), sent as its phi. Compare trajectory.npz's phi with metrics.npz's
# fiedler: they agree to 1e-4 from about 20 s on (docs/experiments.md, section 5).
name: lambda2_grid
seed: 0
time:
  dt: 0.1
  duration: 40.0
world:
  workspace_radius: 8.6
  sensing_radius: 2.0
  obstacles:
  - [0.4, -2.0]
  - [0.4, -1.2]
  - [0.4, -0.4]
  - [0.4, 0.4]
  - [0.4, 1.2]
  - [0.4, 2.0]
  - [0.4, 2.8]
task:
  kind: formation
  alpha: 1.5
  gain: 1.0
  collision_buffer: 0.3
  connectivity_buffer: 0.4
  tolerance: 0.001
  shape:
    a0: [-2.4, -2.4]
    a1: [-1.6, -2.4]
    a2: [-0.8, -2.4]
    a3: [0.0, -2.4]
    a4: [0.8, -2.4]
    a5: [1.6, -2.4]
    a6: [2.4, -2.4]
    a7: [-2.4, -1.6]
    a8: [-1.6, -1.6]
    a9: [-0.8, -1.6]
    a10: [0.0, -1.6]
    a11: [0.8, -1.6]
    a12: [1.6, -1.6]
    a13: [2.4, -1.6]
    a14: [-2.4, -0.8]
    a15: [-1.6, -0.8]
    a16: [-0.8, -0.8]
    a17: [0.0, -0.8]
    a18: [0.8, -0.8]
    a19: [1.6, -0.8]
    a20: [2.4, -0.8]
    a21: [-2.4, 0.0]
    a22: [-1.6, 0.0]
    a23: [-0.8, 0.0]
    a24: [0.0, 0.0]
    a25: [0.8, 0.0]
    a26: [1.6, 0.0]
    a27: [2.4, 0.0]
    a28: [-2.4, 0.8]
    a29: [-1.6, 0.8]
    a30: [-0.8, 0.8]
    a31: [0.0, 0.8]
    a32: [0.8, 0.8]
    a33: [1.6, 0.8]
    a34: [2.4, 0.8]
    a35: [-2.4, 1.6]
    a36: [-1.6, 1.6]
    a37: [-0.8, 1.6]
    a38: [0.0, 1.6]
    a39: [0.8, 1.6]
    a40: [1.6, 1.6]
    a41: [2.4, 1.6]
    a42: [-2.4, 2.4]
    a43: [-1.6, 2.4]
    a44: [-0.8, 2.4]
    a45: [0.0, 2.4]
    a46: [0.8, 2.4]
    a47: [1.6, 2.4]
    a48: [2.4, 2.4]
  edges:
  - [a0, a1]
  - [a1, a2]
  - [a2, a3]
  - [a3, a4]
  - [a4, a5]
  - [a5, a6]
  - [a7, a8]
  - [a8, a9]
  - [a9, a10]
  - [a10, a11]
  - [a11, a12]
  - [a12, a13]
  - [a14, a15]
  - [a15, a16]
  - [a16, a17]
  - [a17, a18]
  - [a18, a19]
  - [a19, a20]
  - [a21, a22]
  - [a22, a23]
  - [a23, a24]
  - [a24, a25]
  - [a25, a26]
  - [a26, a27]
  - [a28, a29]
  - [a29, a30]
  - [a30, a31]
  - [a31, a32]
  - [a32, a33]
  - [a33, a34]
  - [a35, a36]
  - [a36, a37]
  - [a37, a38]
  - [a38, a39]
  - [a39, a40]
  - [a40, a41]
  - [a42, a43]
  - [a43, a44]
  - [a44, a45]
  - [a45, a46]
  - [a46, a47]
  - [a47, a48]
  - [a0, a7]
  - [a1, a8]
  - [a2, a9]
  - [a3, a10]
  - [a4, a11]
  - [a5, a12]
  - [a6, a13]
  - [a7, a14]
  - [a8, a15]
  - [a9, a16]
  - [a10, a17]
  - [a11, a18]
  - [a12, a19]
  - [a13, a20]
  - [a14, a21]
  - [a15, a22]
  - [a16, a23]
  - [a17, a24]
  - [a18, a25]
  - [a19, a26]
  - [a20, a27]
  - [a21, a28]
  - [a22, a29]
  - [a23, a30]
  - [a24, a31]
  - [a25, a32]
  - [a26, a33]
  - [a27, a34]
  - [a28, a35]
  - [a29, a36]
  - [a30, a37]
  - [a31, a38]
  - [a32, a39]
  - [a33, a40]
  - [a34, a41]
  - [a35, a42]
  - [a36, a43]
  - [a37, a44]
  - [a38, a45]
  - [a39, a46]
  - [a40, a47]
  - [a41, a48]
  controller:
    use: lambda2-formation
agents:
- id: a0
  dynamics: single_integrator
  start: [-2.276228, -2.283963]
- id: a1
  dynamics: single_integrator
  start: [-1.500787, -2.276853]
- id: a2
  dynamics: single_integrator
  start: [-0.77607, -2.269152]
- id: a3
  dynamics: single_integrator
  start: [0.03912, -2.251588]
- id: a4
  dynamics: single_integrator
  start: [0.738888, -2.317963]
- id: a5
  dynamics: single_integrator
  start: [1.501302, -2.27876]
- id: a6
  dynamics: single_integrator
  start: [2.210249, -2.286564]
- id: a7
  dynamics: single_integrator
  start: [-2.317377, -1.541968]
- id: a8
  dynamics: single_integrator
  start: [-1.536328, -1.529489]
- id: a9
  dynamics: single_integrator
  start: [-0.747651, -1.488725]
- id: a10
  dynamics: single_integrator
  start: [-0.003856, -1.479006]
- id: a11
  dynamics: single_integrator
  start: [0.740044, -1.509455]
- id: a12
  dynamics: single_integrator
  start: [1.547104, -1.51718]
- id: a13
  dynamics: single_integrator
  start: [2.257695, -1.547652]
- id: a14
  dynamics: single_integrator
  start: [-2.293732, -0.753394]
- id: a15
  dynamics: single_integrator
  start: [-1.550289, -0.766275]
- id: a16
  dynamics: single_integrator
  start: [-0.764777, -0.743775]
- id: a17
  dynamics: single_integrator
  start: [0.00644, -0.749339]
- id: a18
  dynamics: single_integrator
  start: [0.740385, -0.763888]
- id: a19
  dynamics: single_integrator
  start: [1.543519, -0.715197]
- id: a20
  dynamics: single_integrator
  start: [2.242228, -0.714582]
- id: a21
  dynamics: single_integrator
  start: [-2.239624, 0.023439]
- id: a22
  dynamics: single_integrator
  start: [-1.512066, -0.009418]
- id: a23
  dynamics: single_integrator
  start: [-0.716259, 0.058808]
- id: a24
  dynamics: single_integrator
  start: [0.054049, 0.039453]
- id: a25
  dynamics: single_integrator
  start: [0.770721, -0.03625]
- id: a26
  dynamics: single_integrator
  start: [1.519866, 0.019694]
- id: a27
  dynamics: single_integrator
  start: [2.241349, 0.011854]
- id: a28
  dynamics: single_integrator
  start: [-2.267104, 0.780881]
- id: a29
  dynamics: single_integrator
  start: [-1.555524, 0.740149]
- id: a30
  dynamics: single_integrator
  start: [-0.773093, 0.724906]
- id: a31
  dynamics: single_integrator
  start: [0.052181, 0.745123]
- id: a32
  dynamics: single_integrator
  start: [0.769869, 0.752243]
- id: a33
  dynamics: single_integrator
  start: [1.567504, 0.799611]
- id: a34
  dynamics: single_integrator
  start: [2.299001, 0.693895]
- id: a35
  dynamics: single_integrator
  start: [-2.278439, 1.540511]
- id: a36
  dynamics: single_integrator
  start: [-1.489881, 1.501463]
- id: a37
  dynamics: single_integrator
  start: [-0.70534, 1.480387]
- id: a38
  dynamics: single_integrator
  start: [-0.019846, 1.548051]
- id: a39
  dynamics: single_integrator
  start: [0.761472, 1.580072]
- id: a40
  dynamics: single_integrator
  start: [1.525656, 1.501004]
- id: a41
  dynamics: single_integrator
  start: [2.268673, 1.487266]
- id: a42
  dynamics: single_integrator
  start: [-2.31833, 2.298912]
- id: a43
  dynamics: single_integrator
  start: [-1.502565, 2.318837]
- id: a44
  dynamics: single_integrator
  start: [-0.782638, 2.330673]
- id: a45
  dynamics: single_integrator
  start: [-0.008622, 2.327232]
- id: a46
  dynamics: single_integrator
  start: [0.747016, 2.257936]
- id: a47
  dynamics: single_integrator
  start: [1.527494, 2.310944]
- id: a48
  dynamics: single_integrator
  start: [2.28483, 2.262434]

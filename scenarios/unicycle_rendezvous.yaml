# The paper's rendezvous simulation (Kan, Shea and Dixon, "Rendezvous for Mobile
# Agents with Nonholonomic Constraints"): six unicycles, one informed robot that
# follows a dipolar navigation function to p* = (0, 0) with theta* = 0, five
# followers doing connectivity-preserving consensus on what they sense.
#
# From the paper: R = 2 m, delta_1 = delta_2 = 0.4 m, alpha = 1.2, R_w = 5 m,
# goal [0, 0], heading 0, a connected start (a spanning tree rooted at the
# informed robot), one informed robot.
#
# Not in the paper, chosen here (docs/heading.md has the measurements):
# - epsilon_nh = 0.1. Within about sqrt(eps) of p* the dipolar function is a
#   bowl phi ~ |p - p*|^2 / eps^(1/alpha), so the closed loop there has gain
#   ~ 2 k_v / eps^(1/alpha): 13.6 k_v for eps = 0.1, 24.4 k_v for eps = 0.05.
#   With forward Euler at dt = 0.1, eps = 0.05 and k_v = 1 overshoot the goal
#   and chatter around it (final distance 0.07 m after 60 s); eps = 0.1 keeps
#   dt * 13.6 k_v = 1.36 < 2 and converges.
# - k_v = 1.0: the group reaches the goal within 30-65 s from random starts;
#   k_v = 0.5 takes 60-100 s.
# - k_w = 2.0: the heading loop theta~[k+1] = (1 - k_w dt) theta~[k] is
#   stable for k_w dt < 2 and does not ring for k_w dt < 1.
# - 100 s, so that random starts have time to arrive.
# - heading_mode: paper (the law as published). `reverse` is the option that
#   also reaches theta*; see docs/heading.md.
name: unicycle_rendezvous
seed: 1
time:
  dt: 0.1
  duration: 100.0
  realtime: 0
world:
  workspace_radius: 5.0
  sensing_radius: 2.0
  obstacles: []
task:
  kind: rendezvous
  goal: [0.0, 0.0]
  goal_heading: 0.0
  informed: [r0]
  alpha: 1.2
  epsilon: 0.1
  gain_linear: 1.0
  gain_angular: 2.0
  collision_buffer: 0.4
  connectivity_buffer: 0.4
  tolerance: 0.05
  heading_mode: paper
# Used only by `tether sweep` (random starts per seed) and for agents without a start.
placement: {kind: random, center: [0.0, 0.0], radius: 4.0}
agents:
  - {id: r0, dynamics: unicycle, start: [2.6798, 1.7390, -2.1958]}
  - {id: r1, dynamics: unicycle, start: [1.2339, 0.6234, -0.1118]}
  - {id: r2, dynamics: unicycle, start: [2.1259, 2.3342, 2.4801]}
  - {id: r3, dynamics: unicycle, start: [2.5815, 1.2829, -0.4856]}
  - {id: r4, dynamics: unicycle, start: [1.0927, 2.1408, 0.5624]}
  - {id: r5, dynamics: unicycle, start: [2.5083, 2.9192, -2.9877]}

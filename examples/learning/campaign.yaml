# The learned policy against the paper's law: scenarios/unicycle_rendezvous.yaml from 20
# random feasible starts (seeds 1000-1019, none of them used in training), each run a real
# distributed `tether run` (a world and six agent processes on Zenoh).
#   tether campaign examples/learning/campaign.yaml --out runs/learning-campaign
# (from the repository root: the policy's path is relative to the current directory).
name: learned-vs-paper
scenario: ../../scenarios/unicycle_rendezvous.yaml
mode: distributed
seeds: {first: 1000, count: 20}
grid:
  task.controller:
    - {use: rendezvous}
    - {use: policy, params: {path: examples/learning/result/policy.npz}}

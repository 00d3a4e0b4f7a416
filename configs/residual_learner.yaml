# The residual tendency learner (docs/learning.md, "Learning from the outcome"): the network's output is added to
# the greedy rule's tendency (features.residual: the rule's tendency is the state's last entry), and the reward is
# the outcome only, r = r_s + r_n (no r_dt). It starts where the rule drives and learns, from what the driving
# achieved, where to depart from it; the state adds what the rule does not look at (configs/outcome_learner.yaml).
#   tendency train --scenario dense-highway --variant paper --steps 10000 --seeds 0 --config configs/residual_learner.yaml --out runs/residual
features:
  progress_horizons_s: [16.0]
  rear: true
  lane_flow: true
  residual: true
reward:
  tendency_scale: 0.0

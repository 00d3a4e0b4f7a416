# The outcome-rewarded tendency learner (docs/learning.md, "Learning from the outcome"): the reward is what the
# driving achieved, r = r_s + r_n (speed and proximity, paper Eqs. 28-29), with no r_dt -- the greedy rule is not
# the teacher, only the reference it is measured against. The state adds what that rule does not look at: the
# interaction model's progress per lane over 16 s as well as 8 s, the gap behind and the follower's closing speed
# per lane, and each lane's flow (the mean speed of its traffic ahead). The planner is the default one.
#   tendency train --scenario dense-highway --variant paper --steps 10000 --seeds 0 --config configs/outcome_learner.yaml --out runs/outcome
features:
  progress_horizons_s: [16.0]
  rear: true
  lane_flow: true
reward:
  tendency_scale: 0.0

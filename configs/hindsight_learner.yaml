# The hindsight tendency learner (docs/learning.md, "Learning from hindsight"): r_dt points at the lane that
# turned out to be the most open, judged on the episode's own recorded traffic once it has been driven -- for
# every step, an IDM ghost of the ego follows what actually was ahead of it in each lane for 10 s
# (src/tendency/learning/hindsight.py) -- instead of the greedy rule's forecast, which assumes every lane's
# leader keeps its speed. The rule is the reference, not the teacher. The state adds what lets the network
# anticipate what the forecast misses: the 16 s roll-out, the gap behind and the follower's speed, each lane's
# flow (configs/outcome_learner.yaml).
#   tendency train --scenario dense-highway --variant paper --steps 10000 --seeds 0 --config configs/hindsight_learner.yaml --out runs/hindsight
features:
  progress_horizons_s: [16.0]
  rear: true
  lane_flow: true
reward:
  open_lane_rule: hindsight

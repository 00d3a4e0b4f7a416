# Training loop of the end-to-end SAC baseline (tendency train --agent sac-e2e --config configs/sac_e2e.yaml).
# SAC's own settings are the tendency learner's (no `sac:` section here); only the bookkeeping differs, since
# a run is 30x longer: a checkpoint (replay buffer included) every 10 000 steps, a log row every 1 000.
training:
  checkpoint_every: 10000
  log_every: 1000

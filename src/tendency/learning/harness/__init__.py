"""The training harness every learner shares, as stable-baselines3's ``common/``: the run's spec and directory
(``run``), checkpoints (``checkpoint``, ``seed_checkpoint``), the seed loop and its SB3 callback (``loop``,
``callback``), logging, progress, signals and summaries, the SAC helpers (``sac``), and what a learner must
provide (``protocols``). The learners themselves: :mod:`tendency.learning.learners`."""

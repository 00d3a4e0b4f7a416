"""The adversarial stress suite (``tendency stress``): episode families that break planners, perception and
solver fault injection, run serially or as Ray tasks, summarised per family (docs/stress.md).

- :mod:`~tendency.stress.families`: the families and the ranges each draws from;
- :mod:`~tendency.stress.perception`: noise, dropouts and late discovery in what the agent perceives;
- :mod:`~tendency.stress.faults`: solver faults injected where the planner calls its NLP solver (IPOPT or the SQP);
- :mod:`~tendency.stress.runner`: one episode as a task, and the per-family summary;
- :mod:`~tendency.stress.suite`: the run (serial or Ray) and its directory; :mod:`~tendency.stress.report`: stress.md;
- :mod:`~tendency.stress.falsify`: ``tendency falsify``, an Optuna search of each family's parameter box, and
  the replayable case files (``tendency evaluate --case``).
"""
from tendency.stress.families import FAMILIES, Family, families

__all__ = ["FAMILIES", "Family", "families"]

"""The learners ``tendency train --agent`` trains, keyed by agent name.

Everything around the learning algorithm is shared by every learner: the seed loop (``loop.py``), the
SB3 callback, logging, checkpoints, signals, summaries and the seeds' fan-out (Ray). A learner supplies only what
differs (:class:`~tendency.learning.harness.protocols.Learner`): its environment, its SB3 model, and the per-step
accounting of what its environment reports.
"""
from __future__ import annotations

from collections.abc import Callable

from tendency.errors import ConfigError
from tendency.learning.harness.protocols import Learner
from tendency.names import END_TO_END, LEARNED_AGENTS, TENDENCY
from tendency.learning.learners.e2e import EndToEndLearner
from tendency.learning.learners.tendency import TendencyLearner

AGENTS = LEARNED_AGENTS  # what --agent accepts


def _tendency_learner() -> Learner:
    return TendencyLearner()


def _end_to_end_learner() -> Learner:
    return EndToEndLearner()


# Factories, imported on use (a learner brings in torch and its simulator stack).
LEARNERS: dict[str, Callable[[], Learner]] = {TENDENCY: _tendency_learner, END_TO_END: _end_to_end_learner}


def learner_for(agent: str) -> Learner:
    """The learner of ``--agent``; an unknown agent is a one-line ConfigError."""
    if agent in LEARNERS:
        return LEARNERS[agent]()
    raise ConfigError(f"--agent: unknown agent '{agent}'; allowed: {', '.join(AGENTS)}")

"""What a learner provides to the shared training harness (the seed loop, the SB3 callback, checkpoints,
summaries): its environment, its SB3 model and the per-step accounting of what its environment reports.

The environment a learner builds is a gymnasium env with ``get_state() -> bytes`` / ``set_state(bytes)``
(everything that evolves mid-episode, for bit-exact resume, as JSON: never a pickle) whose step ``info`` may
carry ``min_gap_m`` and, on an episode's last step, ``episode_summary``: a flat dict with at least ``return``,
``steps`` and ``collided`` (one row of ``episodes.csv``). The learners themselves: :mod:`tendency.learning.learners`.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from tendency.learning.harness.run import RunSpec


class StepAccounting(Protocol):
    """A learner's bookkeeping inside the training callback, over its run totals (checkpointed)."""

    def on_step(self, info: Mapping[str, Any]) -> None:
        """One environment step's ``info``: update the run totals and the current log interval."""

    def record(self, logger: Any) -> None:
        """Write the log interval's metrics to the SB3 ``logger`` (one progress.csv row); start a new interval."""

    def postfix(self) -> str:
        """Progress-bar text after the shared ``ret .. | coll ..``, e.g. ``fb 2 | ms 4.1``."""

    def summary(self) -> dict[str, Any]:
        """The learner's entries of ``training_summary.json``, from the run totals."""


class Learner(Protocol):
    agent: str  # its key in LEARNERS, recorded in config.yaml and in every checkpoint
    totals_type: type  # dataclass of the run totals its accounting keeps (JSON fields; saved in progress.json)

    def observation_names(self, spec: RunSpec) -> tuple[str, ...]:
        """The observation entries of ``spec``'s env; a checkpoint whose names differ is refused."""

    def build_env(self, spec: RunSpec) -> Any:
        """A fresh training env for ``spec`` (see the module docstring)."""

    def make_model(self, vec_env: Any, spec: RunSpec, seed: int) -> Any:
        """A new SB3 off-policy model on ``vec_env``."""

    def load_model(self, saved: Any, vec_env: Any, *, where: str = "model") -> Any:
        """The model saved in a checkpoint (a :class:`~tendency.learning.harness.checkpoint.SavedModel`), continuing on
        ``vec_env``; ``where`` names the file in errors."""

    def accounting(self, totals: Any) -> StepAccounting:
        """The per-step accounting over ``totals`` (an instance of ``totals_type``, fresh or restored)."""

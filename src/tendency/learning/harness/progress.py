"""The training loop's bookkeeping of one seed, saved in every checkpoint (``progress.json``).

Every learner shares the episodes and the safety counters; what only one learner counts (the tendency
learner: planner fallbacks and solve times) is its ``totals`` dataclass. At the checkpoint boundary both
are one flat JSON object, the layout checkpoints have always had.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np

Totals = TypeVar("Totals")


@dataclass
class TrainingProgress(Generic[Totals]):
    totals: Totals  # the learner's own running totals (a dataclass of JSON-friendly fields)
    step: int = 0  # environment steps done at the last checkpoint
    wall_time_s: float = 0.0  # training time over every session, at the last checkpoint
    episodes: list[dict[str, Any]] = field(default_factory=list)  # one row of episodes.csv per finished episode
    collisions: int = 0
    min_gap_m: float | None = None  # smallest bumper gap seen so far (None: no step yet)
    last_logged: int = 0  # step of the last progress.csv row
    last_saved: int = 0  # step of the last checkpoint

    @property
    def last_return(self) -> float:
        return self.episodes[-1]["return"] if self.episodes else float("nan")

    def add_episode(self, end_step: int, summary: dict[str, Any]) -> None:
        self.collisions += int(summary["collided"])
        self.episodes.append({"episode": len(self.episodes), "end_step": end_step,
                              **{k: json_number(v) for k, v in summary.items()}})

    def note_gap(self, gap: float) -> None:
        self.min_gap_m = gap if self.min_gap_m is None else min(self.min_gap_m, gap)

    def to_dict(self) -> dict[str, Any]:
        shared = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "totals"}
        return {**shared, **dataclasses.asdict(self.totals)}

    @classmethod
    def from_dict(cls, data: dict[str, Any], totals_type: type[Totals]) -> TrainingProgress[Totals]:
        own = {f.name for f in dataclasses.fields(totals_type)}
        shared = {f.name for f in dataclasses.fields(cls)} - {"totals"}
        return cls(totals=totals_type(**{k: v for k, v in data.items() if k in own}),
                   **{k: v for k, v in data.items() if k in shared})


def json_number(v: Any) -> Any:
    """``v`` as JSON can hold it: ints stay ints, NaN and infinities become None."""
    if isinstance(v, (bool, str)) or v is None:
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    v = float(v)
    return v if math.isfinite(v) else None

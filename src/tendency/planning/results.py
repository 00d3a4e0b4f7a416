"""What the planner takes and returns: the step's local objective, the failure-ladder rung, the plan."""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np


class Rung(IntEnum):
    """Rung of the failure ladder that produced a plan (see :mod:`tendency.planning.nmpc`)."""

    NOMINAL = 0
    RETRY = 1
    RELAXED = 2
    EMERGENCY = 3


@dataclass(frozen=True)
class Objective:
    """The local objective for one step: per-lane terminal targets and their weights."""

    targets: np.ndarray  # (m, 3) [s, d, heading], absolute s
    weights: np.ndarray  # (m,) sum 1


@dataclass(frozen=True)
class PlanResult:
    """What one planner step returns."""

    control: np.ndarray  # (2,) [v, delta_f] to apply now
    states: np.ndarray  # (N_p + 1, 3) planned [s, d, heading], absolute s
    controls: np.ndarray  # (N_p, 2) planned [v, delta_f]
    rung: Rung  # which rung of the failure ladder produced the plan
    status: str  # solver return status of the rung used (or "emergency (brake|hold|accelerate[, keep offset|, to the next lane])")
    solve_ms: float  # wall time of the whole step, all rungs [ms]
    iterations: int  # solver iterations, summed over rungs
    cost: float  # objective of the accepted plan (nan for emergency)
    lane_weights: np.ndarray  # (m,) terminal weights used
    targets: np.ndarray  # (m, 3) lane targets [s, d, heading]
    failures: tuple[str, ...] = ()  # statuses of the rungs that failed before this one

    @property
    def fallback(self) -> bool:
        return self.rung != Rung.NOMINAL

"""Solver fault injection: failed solves, NaN solutions and exceptions, at a set rate, inside the planner.

:func:`inject_solver_faults` wraps the NLP ``solver`` (IPOPT's, or the SQP's with ``planner.solver: sqp``) of
each of the planner's three problems (nominal, retry, relaxed) in a :class:`FaultySolver`. Each call draws
whether a fault replaces its outcome:

- ``failure``: the solve runs, but its status reads ``Injected_Solver_Failure`` (as if the solver gave up);
- ``nan``: the solve runs and reports success, but its solution is NaN (the planner's finiteness check must
  reject it);
- ``exception``: the call raises :class:`InjectedSolverFault` (the planner's catch-all must end in the
  emergency plan).

Every injected fault is appended to the shared :class:`FaultLog` with the step it happened in, so that the
episode loop can check that each one was answered by the failure ladder: the step's plan lists at least as
many failed attempts as faults were injected, and its control is finite. The planner code is not changed; the
wrapper sits where the planner calls the solver.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

FAULT_KINDS = ("failure", "nan", "exception")
INJECTED_FAILURE_STATUS = "Injected_Solver_Failure"


class InjectedSolverFault(RuntimeError):
    """The exception the fault injector raises in place of a solver call."""


@dataclass
class FaultLog:
    """Every injected fault of an episode: ``(step, problem, kind)``."""

    step: int = 0  # the episode loop sets it before each agent step
    faults: list[tuple[int, str, str]] = field(default_factory=list)

    def counts(self) -> dict[str, int]:
        return {kind: sum(1 for _, _, k in self.faults if k == kind) for kind in FAULT_KINDS}

    def at_step(self, step: int) -> int:
        return sum(1 for s, _, _ in self.faults if s == step)


class FaultySolver:
    """A CasADi solver ``Function`` stand-in that injects faults at ``rate`` per call (see the module doc)."""

    def __init__(self, solver, rng: np.random.Generator, rate: float, log: FaultLog, problem: str) -> None:
        self.solver, self.rng, self.rate, self.log, self.problem = solver, rng, rate, log, problem
        self._status: str | None = None  # the status stats() reports for the last call, if overridden

    def __call__(self, **kwargs):
        self._status = None
        # both draws every call, so the fault sequence depends on the call count only
        fault, kind = self.rng.random() < self.rate, FAULT_KINDS[int(self.rng.integers(len(FAULT_KINDS)))]
        if fault:
            self.log.faults.append((self.log.step, self.problem, kind))
            if kind == "exception":
                raise InjectedSolverFault(f"injected fault in the {self.problem} solve")
        sol = self.solver(**kwargs)
        if fault and kind == "failure":
            self._status = INJECTED_FAILURE_STATUS
        elif fault and kind == "nan":
            sol = dict(sol)
            sol["x"] = np.full(np.asarray(sol["x"]).shape, np.nan)
        return sol

    def stats(self) -> dict:
        stats = dict(self.solver.stats())
        if self._status is not None:
            stats["return_status"] = self._status
        return stats


PLANNER_PROBLEMS = ("_nominal", "_retry", "_relaxed")  # TendencyPlanner's built problems, by attribute


def inject_solver_faults(planner, rng: np.random.Generator, rate: float, log: FaultLog) -> None:
    """Wrap the solver of each of ``planner``'s problems in a :class:`FaultySolver` sharing ``rng`` and ``log``
    (re-wrapping an already wrapped planner replaces the earlier injector)."""
    for attr in PLANNER_PROBLEMS:
        problem = getattr(planner, attr)
        solver = problem.solver.solver if isinstance(problem.solver, FaultySolver) else problem.solver
        setattr(planner, attr, dataclasses.replace(problem, solver=FaultySolver(solver, rng, rate, log, attr[1:])))


def remove_solver_faults(planner) -> None:
    """Undo :func:`inject_solver_faults` (the cached planner serves fault-free episodes afterwards)."""
    for attr in PLANNER_PROBLEMS:
        problem = getattr(planner, attr)
        if isinstance(problem.solver, FaultySolver):
            setattr(planner, attr, dataclasses.replace(problem, solver=problem.solver.solver))

"""Initial guesses of the NLP: the shifted previous plan and the interaction model's roll-out."""
from __future__ import annotations

import functools

import numpy as np

from tendency.planning.config import PlannerConfig
from tendency.planning.layout import Layout
from tendency.planning.model import bicycle_rollout
from tendency.planning.step import StepData
from tendency.prediction.idm import LaneTargets


def hot_starts(cfg: PlannerConfig, L: Layout, step: StepData, lane_rollout: LaneTargets | None,
               prev_z: np.ndarray | None) -> list[np.ndarray]:
    """Decision vectors to start from: the previous plan ``prev_z`` shifted by one step (if any), and the
    interaction model's speed roll-out for the highest-weight lane of ``step.objective`` with a smooth lateral
    move to that lane, starting at once or (for a lane change) half-way through the horizon.

    With ``cfg.hot_start`` off (the naive reference): one guess, holding the current speed, wheels straight.
    """
    guesses = []
    x0 = step.x0
    v0 = step.u_prev[0]  # the current speed, >= 0
    d0 = x0[1]

    def pack(controls: np.ndarray) -> np.ndarray:
        """The guess of inputs ``controls`` (N_p rows as given, or N_c rows, the last held); single shooting
        (the SQP's layout) holds the inputs only, so it needs no roll-out of the states."""
        if L.single:
            return L.pack(None, controls)
        rolled = controls if len(controls) == L.N else L.held(controls)
        return L.pack(bicycle_rollout(x0, rolled, cfg.dt, cfg.geometry.wheelbase), controls)

    if not cfg.hot_start:
        return [pack(np.tile([v0, 0.0], (L.N, 1)))]
    if prev_z is not None:
        controls = L.inputs(prev_z)
        guesses.append(pack(np.vstack([controls[1:], controls[-1:]])))
    objective = step.objective
    lane = int(np.argmax(objective.weights))
    if lane_rollout is not None:
        v_plan = lane_rollout.v_rollout[lane, 1:]
    else:
        v_plan = np.full(L.N, v0)
    # limit to what the increment constraint admits, so the guess is close to feasible
    dv = cfg.accel_rate * cfg.dt
    limited = []
    prev = float(v0)
    for v in v_plan.tolist():
        prev = min(max(v, prev - dv), prev + dv)  # np.clip's value, without a ufunc call per step
        limited.append(max(prev, 0.0))
    v_lim = np.array(limited)
    # steer toward the lane centre with a smooth lateral profile, then roll the model to stay consistent;
    # a second profile moves only in the horizon's second half (first pass or drop behind, then merge)
    d_target = objective.targets[lane, 1]
    s_path = np.concatenate([[0.0], np.cumsum(v_lim * cfg.dt)])
    ds_path = np.maximum(gradient(s_path), 1e-3)
    step_length = np.maximum(v_lim * cfg.dt, 1e-3)
    for smooth in lateral_profiles(L.N)[: 2 if abs(d_target - d0) > 0.5 else 1]:
        d_path = d0 + (d_target - d0) * smooth
        heading = np.arctan2(gradient(d_path), ds_path)
        heading[0] = x0[2]
        steer = np.arctan(cfg.geometry.wheelbase * np.diff(heading) / step_length)
        controls = np.empty((L.N, 2))
        controls[:, 0] = v_lim
        controls[:, 1] = np.clip(steer, -cfg.max_steer, cfg.max_steer)
        guesses.append(pack(controls))
    return guesses


@functools.lru_cache(maxsize=8)
def lateral_profiles(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(n + 1,) the lateral move's shape over a horizon of ``n`` steps, 0 -> 1 (a quintic): starting at once,
    and starting half-way through. They depend on the horizon only, so they are computed once (read-only)."""
    progress = np.linspace(0.0, 1.0, n + 1)
    profiles = []
    for start in (0.0, 0.5):
        frac = np.clip((progress - start) / (1.0 - start), 0.0, 1.0)
        smooth = frac**3 * (10 - 15 * frac + 6 * frac**2)  # quintic 0 -> 1
        smooth.flags.writeable = False
        profiles.append(smooth)
    return tuple(profiles)


def gradient(f: np.ndarray) -> np.ndarray:
    """``np.gradient(f)`` of a 1-D float array (unit spacing, first-order edges), the same values without its
    generic n-dimensional set-up, which costs more than the arithmetic at this size."""
    out = np.empty_like(f)
    out[1:-1] = (f[2:] - f[:-2]) / 2.0
    out[0] = f[1] - f[0]
    out[-1] = f[-1] - f[-2]
    return out

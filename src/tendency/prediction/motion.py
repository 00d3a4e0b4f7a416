"""Motion prediction of the selected traffic over the planner's horizon: where each car will be, laterally.

The planner's obstacle slots have always been predicted at constant velocity: ``d(t) = d + v sin(heading) t``.
That is right for a car keeping its lane and wrong for a car changing lane: a car cutting in at 1 m/s lateral
speed is predicted to drive on across the ego's lane and beyond (clipped at the road edge), so it blocks the
whole road over the horizon and every rung of the ladder may be infeasible. A lane change ends at the target
lane's centre, with the lateral speed decaying on the way (highway-env's traffic, like a human driver, steers
to the lane centre with a first-order lateral controller).

:func:`lane_change_lateral` predicts exactly that: the target lane is the neighbour lane a car moving away
from its own lane's centre moves into (or its own lane when it moves toward that centre), and the offset to
the target centre decays critically damped with time constant ``time_constant_s``:

    d(t) = c + (e0 + (vd0 + e0 / T) t) exp(-t / T),     e0 = d0 - c

which matches the car's lateral position ``d0`` and lateral speed ``vd0`` now and settles on the centre ``c``
without overshoot. A car with (almost) no lateral speed is predicted where it is (constant velocity), so a
car keeping its lane, off centre or not, is predicted exactly as before.
"""
from __future__ import annotations

import numpy as np

from tendency.perception.scene import D, HEADING, SPEED, LaneMap

LATERAL_PREDICTIONS = ("constant-velocity", "lane-change")
LANE_CHANGE_MIN_LATERAL_SPEED = 0.2  # [m/s] below this a car is taken to keep its lane (constant velocity)


def constant_velocity_lateral(state: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(d(t), heading(t)) at times ``t`` [s] for a car ``[s, d, heading, speed]`` keeping its velocity."""
    vd = state[SPEED] * np.sin(state[HEADING])
    return state[D] + vd * t, np.full(t.shape, float(state[HEADING]))


def lane_change_lateral(state: np.ndarray, t: np.ndarray, lanes: LaneMap, *, time_constant_s: float = 0.5
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(d(t), heading(t)) at times ``t`` [s] for a car ``[s, d, heading, speed]`` that may be changing lane.

    See the module doc for the model. The target lane: a car moving away from its own lane's centre is
    heading into the neighbour lane on that side; one moving toward its lane's centre (it has crossed the
    lane line already, or is re-centring) settles on it. The heading follows the predicted path,
    ``atan2(d'(t), v cos(heading))``.
    """
    speed, heading = float(state[SPEED]), float(state[HEADING])
    vd0 = speed * np.sin(heading)
    if abs(vd0) < LANE_CHANGE_MIN_LATERAL_SPEED:
        return constant_velocity_lateral(state, t)
    d0 = float(state[D])
    own = int(lanes.lane_of(d0))
    leaving = vd0 * (d0 - float(lanes.centres[own])) >= 0.0
    target = int(np.clip(own + (np.sign(vd0) if leaving else 0), 0, lanes.n_lanes - 1))
    centre = float(lanes.centres[target])
    T = float(time_constant_s)
    e0 = d0 - centre
    decay = np.exp(-t / T)
    d = centre + (e0 + (vd0 + e0 / T) * t) * decay
    d_rate = (vd0 - (vd0 + e0 / T) * t / T) * decay
    v_along = max(speed * np.cos(heading), 0.1)
    return d, np.arctan2(d_rate, v_along)


def predict_lateral(state: np.ndarray, t: np.ndarray, lanes: LaneMap, model: str = "constant-velocity", *,
                    time_constant_s: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The lateral prediction ``model`` (one of :data:`LATERAL_PREDICTIONS`) of one car: (d(t), heading(t))."""
    if model == "constant-velocity":
        return constant_velocity_lateral(state, t)
    if model == "lane-change":
        return lane_change_lateral(state, t, lanes, time_constant_s=time_constant_s)
    raise ValueError(f"unknown lateral prediction {model!r}; allowed: {', '.join(LATERAL_PREDICTIONS)}")

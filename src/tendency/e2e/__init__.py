"""The SAC end-to-end baseline (``sac-e2e``, paper Sec. VI): no planner, no safety layer.

Action ``[d_s, a_x]`` -> quintic local trajectory (:mod:`~tendency.e2e.trajectory`) -> PID tracking
(:mod:`~tendency.e2e.tracking`) -> raw plant inputs. :class:`EndToEndEnv` is the training env,
:class:`E2EAgent` the evaluation agent; both use one :class:`E2EController` (observation and pipeline).
"""
from __future__ import annotations

from tendency.e2e.agent import E2EAgent, sb3_policy
from tendency.e2e.config import E2EConfig, PIDGains
from tendency.e2e.controller import ControlStep, E2EController, observation_names
from tendency.e2e.env import E2E_SEED_STREAM, EndToEndEnv
from tendency.e2e.tracking import PID, TrajectoryTracker
from tendency.e2e.trajectory import LocalTrajectory, QuinticPolynomial, SpeedProfile, plan_local_trajectory

__all__ = ["E2E_SEED_STREAM", "PID", "ControlStep", "E2EAgent", "E2EConfig", "E2EController", "EndToEndEnv",
           "LocalTrajectory", "PIDGains", "QuinticPolynomial", "SpeedProfile", "TrajectoryTracker",
           "observation_names", "plan_local_trajectory", "sb3_policy"]

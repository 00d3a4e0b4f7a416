"""``E2EAgent``: the trained end-to-end policy as an agent of the evaluation loop.

:func:`tendency.evaluation.rollout.run_episode` calls ``agent.act(scene)``; the returned
:class:`~tendency.agents.base.Decision` carries the plant inputs in ``plant_input`` (so ``run_episode`` drives
the env with ``step_plant``), their equivalent ``[v, delta_f]`` in ``control`` and a
:class:`~tendency.planning.nmpc.PlanResult` record of the reference trajectory in ``plan``
(:meth:`E2EController.decision`). Observation and action -> trajectory -> tracker are the
:class:`~tendency.e2e.controller.E2EController` the training env uses, so training and evaluation agree.
"""
from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from tendency.agents.base import Decision
from tendency.e2e.config import E2EConfig
from tendency.e2e.controller import E2EController
from tendency.perception.scene import Scene
from tendency.scenarios.config import ScenarioConfig

Policy = Callable[[np.ndarray], np.ndarray]  # observation -> action in [-1, 1]^2


def sb3_policy(model: Any) -> Policy:
    """The deterministic actor of a stable-baselines3 model (``model.predict(obs, deterministic=True)``)."""

    def act(obs: np.ndarray) -> np.ndarray:
        action, _ = model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float32)

    return act


class E2EAgent:
    """The end-to-end baseline's policy (any ``obs -> action`` callable) behind the :class:`Agent` protocol.

    Parameters
    ----------
    policy : observation -> action ``[u_d, u_a]`` in ``[-1, 1]^2``; e.g. :func:`sb3_policy` of a trained SAC
        model, or a lambda in tests. If it has a ``reset()`` it is called at every episode start.
    scenario : the scenario's config (the env's ``unwrapped.config``): lane map, limits, ``dt``.
    config : the baseline's settings; must be the ones the policy was trained with.
    """

    name = "sac-e2e"

    def __init__(self, policy: Policy, scenario: ScenarioConfig, config: E2EConfig | None = None) -> None:
        self.policy = policy
        self.controller = E2EController(config, scenario)
        self.config = self.controller.config

    def reset(self) -> None:
        self.controller.reset()
        if hasattr(self.policy, "reset"):
            self.policy.reset()

    def act(self, scene: Scene) -> Decision:
        started = time.perf_counter()
        obs = self.controller.observe(scene)
        action = np.asarray(self.policy(obs), dtype=np.float32)
        step = self.controller.step(scene, action)
        return self.controller.decision(scene, step, 1e3 * (time.perf_counter() - started))

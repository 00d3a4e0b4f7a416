"""The gymnasium env over a stock highway-env environment (:mod:`tendency.scenarios.stock_highway`: the
simulator adapter, the frames and the changed settings)."""
from __future__ import annotations

from typing import Any

import numpy as np

from tendency.scenarios.env import DrivingEnv
from tendency.scenarios.stock_highway import StockHighwaySimulator


class StockHighwayEnv(DrivingEnv):
    """:class:`DrivingEnv` over a stock highway-env environment.

    Same action and observation as every scenario; the reward is highway-env's own (per 0.1 s step), and the
    episode also ends where highway-env ends it (its ``crashed`` termination; its ``duration``). ``info`` adds
    ``highway_env_reward``, ``highway_env_crashed`` (``vehicle.crashed``, beside our exact-box ``collided``)
    and ``highway_env_return_weight`` (:attr:`StockHighwaySimulator.return_weight`).
    """

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        self._sim.pending_seed = seed
        obs, info = super().reset(seed=seed, options=options)
        return obs, {**info, **self._stock_info()}

    def _advance(self, command: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = super()._advance(command)
        sim: StockHighwaySimulator = self._sim
        if sim.env_terminated and not terminated:
            terminated, truncated, info["completed"] = True, False, False
        elif sim.env_truncated and not (terminated or truncated):
            truncated = True
            info["completed"] = not self._collided_ever and not info["off_road"]
        info.update(self._stock_info())
        return obs, sim.last_reward, terminated, truncated, info

    def _stock_info(self) -> dict[str, Any]:
        sim: StockHighwaySimulator = self._sim
        return {"highway_env_reward": sim.last_reward, "highway_env_crashed": sim.crashed,
                "highway_env_return_weight": sim.return_weight}

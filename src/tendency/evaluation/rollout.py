"""Closed-loop roll-outs of an agent in a scenario (the per-step log: :mod:`tendency.episodes`)."""
from __future__ import annotations

import numpy as np

from tendency.agents.base import Agent
from tendency.episodes import EpisodeLog
from tendency.realtime import collector_off


def run_episode(env, agent: Agent, seed: int, *, keep_traffic: bool = True,
                options: dict | None = None) -> EpisodeLog:
    """Drive one episode (``options``: the env's reset options, e.g. a replay's ``ego_vehicle``). The agent sees
    only the scene; the simulator judges collisions exactly. On a replay the log is paired with the recorded
    human the ego replaced."""
    env.reset(seed=seed, options=options)
    agent.reset()
    base = env.unwrapped
    lanes = base.scene.lane_map
    log = EpisodeLog(seed=seed, n_lanes=lanes.n_lanes, lane_width=lanes.lane_width,
                     lane_centres=None if lanes.uniform_width else tuple(float(c) for c in lanes.centres))
    with collector_off():  # no collector pause inside the control loop (tendency.realtime)
        while True:
            scene = base.scene
            decision = agent.act(scene)
            control = np.asarray(decision.control, dtype=np.float32)
            plant_input = getattr(decision, "plant_input", None)
            if plant_input is None:
                _, _, terminated, truncated, info = env.step(control)
            else:  # raw plant inputs (the end-to-end baseline); wrappers do not forward step_plant
                step_plant = getattr(env, "step_plant", None) or base.step_plant
                _, _, terminated, truncated, info = step_plant(*(float(u) for u in plant_input))
            log.record(scene, decision, control, info, keep_traffic=keep_traffic)
            if terminated or truncated:
                log.finish(info, truncated)
                reference = base.human_reference() if hasattr(base, "human_reference") else None
                if reference is not None:
                    log.pair_with_human(reference, base.config.dt)
                handovers = base.handovers() if hasattr(base, "handovers") else None
                if handovers is not None:
                    log.handovers = handovers
                return log

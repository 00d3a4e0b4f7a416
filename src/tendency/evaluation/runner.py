"""``tendency evaluate``: run an agent for N episodes, write the run directory, return the metrics."""
from __future__ import annotations

import json
import logging
import pathlib
import platform
import time
from typing import Callable

from tendency import __version__
from tendency.agents.base import Agent
from tendency.config import to_dict, write_yaml
from tendency.errors import ConfigError
from tendency.evaluation.metrics import aggregate
from tendency.evaluation.rollout import EpisodeLog, episode_seeds, run_episode
from tendency.planning.config import PlannerConfig
from tendency.resolve import planner_limits_from as planner_config_for  # noqa: F401 - the old name

log = logging.getLogger(__name__)


def check_out_dir(out: pathlib.Path) -> None:
    """Refuse an output directory that already holds files: a run never overwrites another's."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"--out '{out}' already exists and is not empty; choose a new directory")


def evaluate(*, agent: Agent, env, scenario_config, planner_config: PlannerConfig, episodes: int, seed: int,
             out: pathlib.Path, extra_config: dict | None = None,
             on_episode: Callable[[int, EpisodeLog], None] | None = None,
             final_entries: Callable[[], dict] | None = None,
             episode_options: Callable[[int], dict] | None = None) -> dict:
    """Run ``episodes`` episodes with seeds derived from ``seed``; write config, logs and metrics under ``out``.

    ``episode_options(k)``: the env's reset options of episode ``k`` (a replay: which recorded vehicle the ego
    replaces).

    ``final_entries()`` adds entries to metrics.json once the episodes are done (e.g. the checkpoint record
    with the online learner's counters)."""
    seeds = episode_seeds(seed, episodes)
    out.mkdir(parents=True, exist_ok=True)
    (out / "episodes").mkdir(exist_ok=True)
    resolved = {
        "command": "evaluate",
        "agent": agent.name,
        "scenario": scenario_config.name,
        "variant": scenario_config.variant,
        "episodes": episodes,
        "seed": seed,
        "episode_seeds": seeds,
        **(extra_config or {}),
        "scenario_config": to_dict(scenario_config),
        "planner_config": to_dict(planner_config),
        "versions": {"tendency": __version__, "python": platform.python_version()},
    }
    write_yaml(out / "config.yaml", resolved)
    logs = []
    started = time.perf_counter()
    for k, ep_seed in enumerate(seeds):
        ep = run_episode(env, agent, ep_seed, options=episode_options(k) if episode_options else None)
        ep.save(out / "episodes", k)
        logs.append(ep)
        if on_episode:
            on_episode(k, ep)
    metrics = {
        "agent": agent.name,
        "scenario": scenario_config.name,
        "variant": scenario_config.variant,
        "seed": seed,
        **({"tendency": extra_config["tendency"]} if extra_config and "tendency" in extra_config else {}),
        **aggregate(logs),
        "wall_time_s": time.perf_counter() - started,
        **(final_entries() if final_entries else {}),
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics

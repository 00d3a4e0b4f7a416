"""``tendency evaluate``: run an agent for N episodes (serially, or as Ray tasks), write the run directory, return
the metrics.

A run directory is written so that an interrupted run can be continued: ``config.yaml`` first, each episode's
log as it finishes (``EpisodeLog.save``: temporary file, then rename, so a killed run never leaves a half
episode under its final name), ``metrics.json`` last (the same way). The same command on a directory without
``metrics.json`` whose ``config.yaml`` is this run's configuration drives only the missing episodes; the
metrics are those of an uninterrupted run (the episodes are deterministic in their seeds).
"""
from __future__ import annotations

import functools
import json
import logging
import math
import pathlib
import platform
import time
from dataclasses import dataclass
from typing import Any, Callable

import yaml

from tendency import __version__
from tendency.agents.base import Agent
from tendency.config import to_dict
from tendency.errors import ConfigError
from tendency.evaluation.agents import AgentFlags, evaluation_agent
from tendency.evaluation.metrics import aggregate
from tendency.episodes import EpisodeLog, episode_seeds
from tendency.evaluation.rollout import run_episode
from tendency.realtime import thaw
from tendency.fanout import map_tasks, uses_ray
from tendency.outdir import CONFIG_FILE, METRICS_FILE, write_atomically
from tendency.planning.config import PlannerConfig
from tendency.resolve import planner_limits_from as planner_config_for  # noqa: F401 - the old name
from tendency.scenarios import make_scenario

log = logging.getLogger(__name__)




def _first_difference(mine: Any, theirs: Any, key: str = "") -> str | None:
    """The dotted key of the first entry where two loaded YAML documents differ (None: equal; two NaNs are
    the same setting)."""
    if isinstance(mine, dict) and isinstance(theirs, dict):
        for k in [*mine, *(k for k in theirs if k not in mine)]:
            found = _first_difference(mine.get(k), theirs.get(k), f"{key}.{k}" if key else str(k))
            if found is not None:
                return found
        return None
    if isinstance(mine, list) and isinstance(theirs, list) and len(mine) == len(theirs):
        differs = any(_first_difference(a, b) is not None for a, b in zip(mine, theirs))
        return (key or "config") if differs else None
    nans = isinstance(mine, float) and isinstance(theirs, float) and math.isnan(mine) and math.isnan(theirs)
    return None if mine == theirs or nans else (key or "config")


def _short(value: Any, limit: int = 60) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _episodes_done(out: pathlib.Path, resolved: dict, seeds: list[int]) -> dict[int, EpisodeLog]:
    """The episodes an interrupted run of the same configuration left in ``out`` (none for a new directory).
    A different configuration is refused, naming the first setting that differs."""
    config = out / CONFIG_FILE
    if not config.is_file():
        return {}
    stored = yaml.safe_load(config.read_text())
    mine = yaml.safe_load(yaml.safe_dump(to_dict(resolved), sort_keys=False))
    differs = _first_difference(mine, stored)
    if differs is not None:
        get = lambda d: functools.reduce(lambda v, k: v.get(k) if isinstance(v, dict) else None,  # noqa: E731
                                         differs.split("."), d)
        raise ConfigError(f"--out '{out}' holds an unfinished evaluation of another configuration ({differs}: "
                          f"{_short(get(stored))} there, {_short(get(mine))} here); rerun it with its own "
                          f"command or choose a new directory")
    done = {}
    for k, ep_seed in enumerate(seeds):
        path = out / "episodes" / f"episode_{k:03d}.npz"
        if path.is_file():
            done[k] = EpisodeLog.load(path)
            if done[k].seed != ep_seed:
                raise ConfigError(f"--out '{out}': {path.name} has seed {done[k].seed}, not this run's "
                                  f"{ep_seed}; choose a new directory")
    for stale in (out / "episodes").glob(".episode_*.tmp"):  # a write cut short by a kill
        stale.unlink()
    return done


@dataclass(frozen=True)
class AgentRecipe:
    """How a worker rebuilds the agent and scenario of ``tendency evaluate`` (for episodes run as Ray tasks):
    the flags and the arguments of :func:`~tendency.evaluation.agents.evaluation_agent`."""

    flags: AgentFlags
    scenario: str
    variant: str = "default"
    duration_s: float | None = None
    sections: tuple[tuple[str, Any], ...] = ()  # the config file's sections, as items (hashable)
    scenario_settings: tuple[tuple[str, Any], ...] = ()  # --simulator, --scenario-file, as items

    def build(self):
        setup = evaluation_agent(self.flags, scenario=self.scenario, variant=self.variant,
                                 duration_s=self.duration_s, scenario_settings=dict(self.scenario_settings),
                                 sections=dict(self.sections))
        config = setup.scenario_config
        return setup.agent, make_scenario(self.scenario, config.variant, config=config)


_BUILT: dict[str, tuple[Agent, Any]] = {}  # per worker process: each recipe's (by its repr) agent and env, built once


def run_evaluation_episode(task: tuple[AgentRecipe, int, dict | None]) -> EpisodeLog:
    """One evaluation episode ``(recipe, episode seed, reset options)`` (a Ray task): the same log as the serial
    loop's."""
    recipe, ep_seed, options = task
    key = repr(recipe)
    if key not in _BUILT:
        _BUILT[key] = recipe.build()
    agent, env = _BUILT[key]
    return run_episode(env, agent, ep_seed, options=options)


def evaluate(*, agent: Agent, env, scenario_config, planner_config: PlannerConfig, episodes: int, seed: int,
             out: pathlib.Path, extra_config: dict | None = None,
             on_episode: Callable[[int, EpisodeLog], None] | None = None,
             final_entries: Callable[[], dict] | None = None,
             episode_options: Callable[[int], dict] | None = None, recipe: AgentRecipe | None = None,
             jobs: int = 1, ray_address: str | None = None,
             on_resume: Callable[[int], None] | None = None) -> dict:
    """Run ``episodes`` episodes with seeds derived from ``seed``; write config, logs and metrics under ``out``.

    ``episode_options(k)``: the env's reset options of episode ``k`` (a replay: which recorded vehicle the ego
    replaces).

    ``final_entries()`` adds entries to metrics.json once the episodes are done (e.g. the checkpoint record
    with the online learner's counters). With ``jobs > 1`` or a ``ray_address`` the episodes run as Ray tasks,
    each worker rebuilding the agent from ``recipe`` (the same episodes and logs as the serial loop: every
    episode starts from a reset agent and its own seed); ``agent`` and ``env`` then only name the run.

    An unfinished run of the same configuration in ``out`` is continued: only its missing episodes are
    driven (``on_resume(n)`` is told how many are there already); another configuration is refused."""
    seeds = episode_seeds(seed, episodes)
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
    logs = _episodes_done(out, resolved, seeds)  # k -> log
    if logs and on_resume:
        on_resume(len(logs))
    out.mkdir(parents=True, exist_ok=True)
    (out / "episodes").mkdir(exist_ok=True)
    if not (out / CONFIG_FILE).is_file():
        write_atomically(out / CONFIG_FILE, yaml.safe_dump(to_dict(resolved), sort_keys=False))
    todo = [k for k in range(episodes) if k not in logs]
    started = time.perf_counter()
    if uses_ray(jobs, ray_address) and todo:
        if recipe is None:
            raise ValueError("evaluate: episodes as Ray tasks need the agent's recipe")

        def done(i: int, ep: EpisodeLog) -> None:
            ep.save(out / "episodes", todo[i])
            logs[todo[i]] = ep
            if on_episode:
                on_episode(todo[i], ep)

        tasks = [(recipe, seeds[k], episode_options(k) if episode_options else None) for k in todo]
        map_tasks(run_evaluation_episode, tasks, jobs=jobs, address=ray_address, on_result=done)
    else:
        try:
            for k in todo:
                ep = run_episode(env, agent, seeds[k], options=episode_options(k) if episode_options else None)
                ep.save(out / "episodes", k)
                logs[k] = ep
                if on_episode:
                    on_episode(k, ep)
        finally:
            thaw()  # this run's agent and env may go now (tendency.realtime)
    metrics = {
        "agent": agent.name,
        "scenario": scenario_config.name,
        "variant": scenario_config.variant,
        "seed": seed,
        **({"tendency": extra_config["tendency"]} if extra_config and "tendency" in extra_config else {}),
        **aggregate([logs[k] for k in range(episodes)]),
        "wall_time_s": time.perf_counter() - started,
        **(final_entries() if final_entries else {}),
    }
    write_atomically(out / METRICS_FILE, json.dumps(metrics, indent=2))
    return metrics

"""``tendency evaluate``: run an agent for N episodes (serially, or as Ray tasks), write the run directory, return
the metrics."""
from __future__ import annotations

import json
import logging
import pathlib
import platform
import time
from dataclasses import dataclass
from typing import Any, Callable

from tendency import __version__
from tendency.agents.base import Agent
from tendency.config import to_dict, write_yaml
from tendency.errors import ConfigError
from tendency.evaluation.agents import AgentFlags, evaluation_agent
from tendency.evaluation.metrics import aggregate
from tendency.evaluation.rollout import EpisodeLog, episode_seeds, run_episode
from tendency.realtime import thaw
from tendency.fanout import map_tasks, uses_ray
from tendency.planning.config import PlannerConfig
from tendency.resolve import planner_limits_from as planner_config_for  # noqa: F401 - the old name

log = logging.getLogger(__name__)


def check_out_dir(out: pathlib.Path) -> None:
    """Refuse an output directory that already holds files: a run never overwrites another's."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"--out '{out}' already exists and is not empty; choose a new directory")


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
        from tendency.scenarios import make_scenario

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
             jobs: int = 1, ray_address: str | None = None) -> dict:
    """Run ``episodes`` episodes with seeds derived from ``seed``; write config, logs and metrics under ``out``.

    ``episode_options(k)``: the env's reset options of episode ``k`` (a replay: which recorded vehicle the ego
    replaces).

    ``final_entries()`` adds entries to metrics.json once the episodes are done (e.g. the checkpoint record
    with the online learner's counters). With ``jobs > 1`` or a ``ray_address`` the episodes run as Ray tasks,
    each worker rebuilding the agent from ``recipe`` (the same episodes and logs as the serial loop: every
    episode starts from a reset agent and its own seed); ``agent`` and ``env`` then only name the run."""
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
    if uses_ray(jobs, ray_address):
        if recipe is None:
            raise ValueError("evaluate: episodes as Ray tasks need the agent's recipe")

        def done(k: int, ep: EpisodeLog) -> None:
            ep.save(out / "episodes", k)
            if on_episode:
                on_episode(k, ep)

        tasks = [(recipe, s, episode_options(k) if episode_options else None) for k, s in enumerate(seeds)]
        logs = map_tasks(run_evaluation_episode, tasks, jobs=jobs, address=ray_address, on_result=done)
    else:
        try:
            for k, ep_seed in enumerate(seeds):
                ep = run_episode(env, agent, ep_seed, options=episode_options(k) if episode_options else None)
                ep.save(out / "episodes", k)
                logs.append(ep)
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
        **aggregate(logs),
        "wall_time_s": time.perf_counter() - started,
        **(final_entries() if final_entries else {}),
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics

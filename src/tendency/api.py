"""The Python API: what ``tendency evaluate | train | stress | reproduce`` do, as calls that return typed results.

Every call resolves its settings through the same functions as the command line (:mod:`tendency.resolve`,
:mod:`tendency.evaluation.agents`, ...), so the same arguments give the same numbers as the same command; bad
input is a one-line :class:`~tendency.errors.ConfigError` raised before anything is written.

- :func:`make_env`: the gymnasium env of a scenario (the one ``tendency evaluate`` drives);
- :func:`planner_config`: the planner settings ``tendency evaluate`` resolves for a scenario (to build
  :class:`~tendency.agents.MpcAgent` / :class:`TendencyAgent` objects that drive as the CLI's);
- :func:`evaluate`, :func:`train`, :func:`stress`, :func:`reproduce`: the four commands;
- :func:`drive`: an agent driving a highway-env environment the caller made (``gymnasium.make("highway-v0")``).

See docs/api.md.
"""
from __future__ import annotations

import pathlib
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Callable

from tendency.agents import TendencyAgent as _PlannerTendencyAgent
from tendency.errors import ConfigError
from tendency.episodes import episode_seeds
from tendency.evaluation.agents import AgentFlags, EvaluationAgent, evaluation_agent
from tendency.evaluation.metrics import aggregate
from tendency.evaluation.rollout import run_episode
from tendency.evaluation.runner import AgentRecipe, evaluate as run_evaluation
from tendency.fanout import check_jobs, uses_ray
from tendency.learning import train as training
from tendency.learning.config import read_training_file
from tendency.learning.harness.run import TRAINING_SECTIONS
from tendency.learning.policy import resolve_checkpoint
from tendency.models import models_dir
from tendency.names import END_TO_END, EVALUATED_AGENTS, MAX_EPISODES, MAX_SEED, TENDENCY
from tendency.outdir import check_out_dir
from tendency.reproduce import Request, reproduce as run_reproduce
from tendency.resolve import (check_sections, read_config_sections, resolve_configs,
                              scenario_settings as checked_settings)
from tendency.scenarios import make_scenario
from tendency.scenarios.stock_highway import (PREFIX, STOCK_ENV_IDS, StockHighwaySimulator, config_record, stock_config,
                                              stock_env_id)
from tendency.scenarios.stock_highway_env import StockHighwayEnv
from tendency.stress import families as family_list
from tendency.stress.families import BASE_SCENARIO, DEFAULT_FAULT_RATE, STRESS_DURATION_S
from tendency.stress.runner import AgentChoice
from tendency.stress.suite import resume_request, run_stress

AGENT_NAMES = EVALUATED_AGENTS  # what evaluate() accepts as a name (stress(): tendency.names.STRESSED_AGENTS)


# --- results ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EvaluationResult:
    """The metrics of an evaluation (``metrics.json``), the headline numbers as fields."""

    mean_speed_mps: float  # mean over episodes of each episode's mean speed
    speed_std_mps: float  # standard deviation over episodes of those means
    collisions: int
    at_fault_collisions: int
    collision_rate: float
    completion_rate: float
    min_distance_m: float  # smallest bumper gap of any episode (nan: no vehicle was near)
    rung_share: dict[str, float]  # share of the steps each planner rung answered (nominal, retry, ..., emergency)
    episodes: list[dict[str, Any]]  # one summary per episode (seed, collided, end_reason, mean_speed_mps, ...)
    metrics: dict[str, Any]  # the whole metrics.json
    out: pathlib.Path | None  # the run directory; None when none was kept

    @classmethod
    def from_metrics(cls, metrics: dict[str, Any], out: pathlib.Path | None) -> EvaluationResult:
        return cls(mean_speed_mps=metrics["mean_speed_mps"], speed_std_mps=metrics["speed_std_mps"],
                   collisions=metrics["collisions"], at_fault_collisions=metrics["at_fault_collisions"],
                   collision_rate=metrics["collision_rate"], completion_rate=metrics["completion_rate"],
                   min_distance_m=metrics["min_distance_m"], rung_share=dict(metrics["rung_share"]),
                   episodes=list(metrics["per_episode"]), metrics=metrics, out=out)


@dataclass(frozen=True)
class TrainingResult:
    """A finished (or interrupted) training run."""

    out: pathlib.Path  # the run directory (``seed_K/`` per seed; ``tendency train --resume`` continues it)
    summaries: dict[int, dict[str, Any]]  # seed -> training_summary.json
    interrupted: list[int] = field(default_factory=list)  # seeds stopped before their budget (checkpoints kept)


@dataclass(frozen=True)
class StressResult:
    """A stress run: ``stress.json``'s content."""

    total: dict[str, Any]  # over every episode: collisions, at_fault_collisions, unhandled_failures, ...
    families: dict[str, dict[str, Any]]  # the same per family
    stress: dict[str, Any]  # the whole stress.json
    out: pathlib.Path | None  # the run directory; None when none was kept


@dataclass(frozen=True)
class ReproduceResult:
    """A finished reproduction of the paper's comparison."""

    comparison: dict[str, Any]  # comparison.json: metrics per agent, paired differences, the paper's table
    report: pathlib.Path  # report.html
    out: pathlib.Path


# --- settings -----------------------------------------------------------------------------------------
def _sections(config: str | pathlib.Path | Mapping[str, Any] | None,
              allowed: tuple[str, ...] = ("planner", "scenario")) -> dict[str, Any]:
    """A config file (path) or its content (``{"scenario": {...}, "planner": {...}}``) as checked sections."""
    if config is None:
        return {}
    if isinstance(config, (str, pathlib.Path)):
        return read_config_sections(config, allowed)
    if not isinstance(config, Mapping):
        raise ConfigError(f"config: a path to a YAML file or a mapping of sections, got {type(config).__name__}")
    return check_sections(dict(config), allowed)


def _settings(simulator: str | None, scenario_settings: Mapping[str, Any]) -> dict[str, Any]:
    settings = dict(scenario_settings)
    if simulator is not None:
        settings["simulator"] = simulator
    for key in ("scenario_file", "scenario_dir"):
        if settings.get(key) is not None:
            settings[key] = str(pathlib.Path(settings[key]).resolve())
    return settings


def _path(value: str | pathlib.Path | None, name: str) -> pathlib.Path | None:
    if value is None:
        return None
    if not isinstance(value, (str, pathlib.Path)):
        raise ConfigError(f"{name}: a directory path, got {type(value).__name__}")
    return pathlib.Path(value)


def make_env(scenario: str = "dense-highway", variant: str = "default", *, seed: int | None = None,
             simulator: str | None = None, config: str | pathlib.Path | Mapping[str, Any] | None = None,
             duration: float | None = None, render_mode: str | None = None, **scenario_settings: Any):
    """The gymnasium env of a scenario, with the settings ``tendency evaluate`` resolves for it.

    Its action is ``[v, delta_f]`` (speed command and front-wheel angle); ``env.unwrapped.scene`` is the
    :class:`~tendency.perception.scene.Scene` an agent's ``act`` takes.

    :param scenario: a scenario name (``tendency scenarios`` lists them)
    :param variant: one of its variants (``"default"``: its first)
    :param seed: when given, the env is returned reset with this seed (its ``scene`` ready); else not reset
    :param simulator: the backend (``"highway"``, ``"sumo"``), as ``--simulator``; default the scenario's
    :param config: a config file (path) or its content: ``scenario:`` and ``planner:`` sections
    :param duration: the episode's time limit [s], as ``--duration``
    :param render_mode: ``None`` or ``"rgb_array"``
    :param scenario_settings: further scenario settings: ``scenario_file`` (a CommonRoad replay),
        ``scenario_dir`` (an interactive folder), ``reactive=True``
    :return: the env (a :class:`~tendency.scenarios.DrivingEnv`)
    """
    resolved = resolve_configs(scenario, variant, duration_s=duration,
                               scenario_settings=_settings(simulator, scenario_settings), sections=_sections(config))
    cfg = resolved.scenario_config
    env = make_scenario(scenario, cfg.variant, config=cfg, render_mode=render_mode)
    if seed is not None:
        env.reset(seed=_seed(seed))
    return env


def planner_config(scenario: str = "dense-highway", variant: str = "default", *,
                   config: str | pathlib.Path | Mapping[str, Any] | None = None, **scenario_settings: Any):
    """The planner settings ``tendency evaluate --agent mpc`` drives a scenario with.

    :param scenario: a scenario name
    :param variant: one of its variants
    :param config: a config file (path) or its content (``scenario:`` and ``planner:`` sections)
    :param scenario_settings: further scenario settings (as :func:`make_env`'s)
    :return: a :class:`~tendency.planning.config.PlannerConfig`, e.g. for ``MpcAgent(planner_config(...))``
    """
    return resolve_configs(scenario, variant, scenario_settings=_settings(None, scenario_settings),
                           sections=_sections(config)).planner_config


def _seed(seed: Any, name: str = "seed") -> int:
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"{name}: an integer in [0, {MAX_SEED}], got {seed!r}")
    return seed


def _count(value: Any, name: str, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= MAX_EPISODES:
        raise ConfigError(f"{name}: must be >= {low} and <= {MAX_EPISODES}, got {value!r}")
    return value


# --- agents -------------------------------------------------------------------------------------------
class TendencyAgent(_PlannerTendencyAgent):
    """The proposed policy — interaction model -> tendency -> lane weights -> NMPC — with a constructor from a
    trained model. ``TendencyAgent(tendency=0.5)``, ``TendencyAgent("greedy")`` or any callable tendency source
    as :class:`tendency.agents.TendencyAgent` (which this is, plus :meth:`from_model`)."""

    @classmethod
    def from_model(cls, model: str | pathlib.Path, *, scenario: str | None = None, variant: str | None = None,
                   config: str | pathlib.Path | Mapping[str, Any] | None = None) -> TendencyAgent:
        """The agent driving with a trained tendency network (see :func:`load_tendency_model`).

        :param model: a shipped model's name under ``models/`` (e.g. ``"tendency-dense-highway-paper"``) or a
            path: an exported model directory, its ``policy.zip``, a checkpoint, a seed or a training run directory
        :param scenario: the scenario it will drive (default: the one it was trained on)
        :param variant: that scenario's variant (default: the one it was trained on, or ``"default"``)
        :param config: a config file (path) or its sections (``{"planner": {...}}``) over the resolved settings
        :return: a ready :class:`TendencyAgent`
        """
        return load_tendency_model(model, scenario=scenario, variant=variant, config=config)


def load_tendency_model(model: str | pathlib.Path, *, scenario: str | None = None, variant: str | None = None,
                        config: str | pathlib.Path | Mapping[str, Any] | None = None):
    """A :class:`TendencyAgent` driving with a trained network, loaded as ``tendency evaluate
    --checkpoint`` loads it (pickle-free; checked against the scenario); ``TendencyAgent.from_model`` calls this.

    :param model: a shipped model's name under ``models/`` or a path (model directory, ``policy.zip``,
        checkpoint, seed or run directory: a run's best seed)
    :param scenario: the scenario it will drive; default the one it was trained on
    :param variant: that scenario's variant; default the one it was trained on (or ``"default"``)
    :param config: a config file (path) or its content (``scenario:`` and ``planner:`` sections)
    :return: the agent, its planner built with the settings the network was trained through
    """
    if not isinstance(model, (str, pathlib.Path)):
        raise ConfigError(f"model: a shipped model's name or a path, got {type(model).__name__}")
    path = pathlib.Path(model)
    if not path.exists() and isinstance(model, str) and "/" not in model:
        shipped = models_dir() / model
        if not shipped.is_dir():
            names = sorted(p.name for p in models_dir().iterdir() if p.is_dir())
            raise ConfigError(f"model: no file or shipped model '{model}'; shipped: {', '.join(names)}")
        path = shipped
    meta = resolve_checkpoint(path, flag="model").meta
    if meta.get("agent", "tendency") != "tendency":
        raise ConfigError(f"model: '{path}' is a {meta.get('agent')} policy, not a tendency network")
    scenario = scenario or meta.get("scenario") or "dense-highway"
    if variant is None:
        variant = meta.get("variant", "default") if scenario == meta.get("scenario") else "default"
    setup = evaluation_agent(AgentFlags(agent="tendency", checkpoint=path), scenario=scenario, variant=variant,
                             sections=_sections(config))
    learned = setup.agent  # the planner agent evaluate builds; the same source and planner, with from_model
    return TendencyAgent(learned.tendency_source, planner=learned.planner, n_lanes=setup.scenario_config.n_lanes)


def _agent_setup(agent: Any, *, tendency, checkpoint, seed: int, scenario: str, variant: str,
                 duration: float | None, settings: dict, sections: dict, online: bool = False):
    """``(agent object, scenario config, planner config, flags or None, notes)`` for an agent name or object."""
    if isinstance(agent, str):
        if agent not in AGENT_NAMES:
            raise ConfigError(f"agent: unknown agent '{agent}'; allowed: {', '.join(AGENT_NAMES)} or an agent object")
        flags = AgentFlags(agent=agent, tendency=tendency, checkpoint=_path(checkpoint, "checkpoint"), online=online,
                           seed=seed)
        setup = evaluation_agent(flags, scenario=scenario, variant=variant, duration_s=duration,
                                 scenario_settings=settings, sections=sections)
        return setup, flags
    if not callable(getattr(agent, "act", None)) or not callable(getattr(agent, "reset", None)):
        raise ConfigError(f"agent: a name ({', '.join(AGENT_NAMES)}) or an object with act(scene) and reset(), "
                          f"got {type(agent).__name__}")
    for name, given in (("tendency", tendency), ("checkpoint", checkpoint), ("online", online or None)):
        if given is not None:
            raise ConfigError(f"{name}: only applies to an agent given by name; the agent object has its own")

    resolved = resolve_configs(scenario, variant, duration_s=duration, scenario_settings=settings, sections=sections)
    planner = getattr(getattr(agent, "planner", None), "config", None) or resolved.planner_config
    return EvaluationAgent(agent, resolved.scenario_config, planner, tendency=None), None


# --- evaluate -----------------------------------------------------------------------------------------
def evaluate(agent: Any = "mpc", scenario: str = "dense-highway", variant: str = "default", *,
             episodes: int | None = 1, duration: float | None = None, seed: int = 0,
             out: str | pathlib.Path | None = None, config: str | pathlib.Path | Mapping[str, Any] | None = None,
             jobs: int = 1, ray_address: str | None = None, tendency: float | str | None = None,
             checkpoint: str | pathlib.Path | None = None, online: bool = False, simulator: str | None = None,
             on_episode: Callable[[int, dict], None] | None = None, on_resume: Callable[[int, int], None] | None = None,
             on_note: Callable[[str], None] | None = None, **scenario_settings: Any) -> EvaluationResult:
    """Drive ``episodes`` episodes: what ``tendency evaluate`` runs (the command calls this).

    :param agent: a name (``"mpc"``, ``"tendency"``: with ``tendency=``, ``checkpoint=`` or the shipped model,
        ``"sac-e2e"``), resolved exactly as ``--agent``; or an agent object (``MpcAgent``, ``TendencyAgent``, anything
        with ``act(scene) -> Decision`` and ``reset()``), which drives with its own planner settings
    :param scenario: a scenario name
    :param variant: one of its variants
    :param episodes: how many episodes; None: a replay's every recorded vehicle (a replay drives at most one
        episode per recorded vehicle), an interactive scenario's 1
    :param duration: the episode's time limit [s]; default the scenario's
    :param seed: the run seed (each episode's seed derives from it)
    :param out: the run directory to write (new or empty, or an unfinished evaluation of the same settings, which
        is continued); None: written to a temporary directory that is removed afterwards
    :param config: a config file (path) or its content (``scenario:`` and ``planner:`` sections)
    :param jobs: episodes in parallel as Ray tasks (only for an agent given by name)
    :param ray_address: run the episodes on the Ray cluster at this address (``"auto"`` or ``HOST:PORT``)
    :param tendency: ``agent="tendency"``: a constant in [-1, 1] or ``"greedy"`` instead of a network
    :param checkpoint: ``agent="tendency"`` or ``"sac-e2e"``: the trained policy (default the shipped model)
    :param online: ``agent="tendency"``: keep training its network (SAC) while it drives (``jobs=1``, a new ``out``)
    :param simulator: the backend, as ``--simulator``
    :param on_episode: called ``(k, summary)`` after each episode
    :param on_resume: called ``(done, episodes)`` when an unfinished evaluation in ``out`` is continued
    :param on_note: called with each note on the run's settings (e.g. a model trained on other traffic)
    :param scenario_settings: ``scenario_file`` (a replay's CommonRoad file), ``scenario_dir`` (an interactive
        scenario's folder), ``reactive`` (a replay's vehicles hand over to IDM), as the options of the same names
    :return: an :class:`EvaluationResult`
    """
    note = on_note or (lambda text: None)
    seed = _seed(seed, "--seed")
    if episodes is not None:
        episodes = _count(episodes, "--episodes")
    out = _path(out, "out")
    if isinstance(jobs, bool) or not isinstance(jobs, int):
        raise ConfigError(f"jobs: an integer >= 1, got {jobs!r}")
    known = {k: scenario_settings.pop(k) for k in ("scenario_file", "scenario_dir", "reactive")
             if k in scenario_settings}
    settings, episodes = checked_settings(scenario, simulator=simulator, duration=duration, episodes=episodes,
                                          **known)
    settings.update(scenario_settings)
    if out is not None:
        check_out_dir(out, resumable=True)  # an interrupted run of the same settings is continued
    check_jobs(jobs, ray_address)
    if online and uses_ray(jobs, ray_address):
        raise ConfigError("--online: one network keeps learning from episode to episode; run it with --jobs 1")
    if online and out is not None and (out / "config.yaml").exists():
        raise ConfigError(f"--out '{out}' holds an unfinished evaluation; --online cannot continue one "
                          f"(the network's learning is not saved with the episodes); choose a new directory")
    sections = _sections(config)
    setup, flags = _agent_setup(agent, tendency=tendency, checkpoint=checkpoint, seed=seed, scenario=scenario,
                                variant=variant, duration=duration, settings=settings, sections=sections,
                                online=online)
    if flags is None and uses_ray(jobs, ray_address):
        raise ConfigError("jobs: an agent object drives in this process; give the agent by name for jobs > 1")
    recipe = None if flags is None else AgentRecipe(flags, scenario, variant, duration, tuple(sections.items()),
                                                    tuple(settings.items()))
    for text in getattr(setup, "notes", ()):
        note(text)
    cfg = setup.scenario_config
    env = make_scenario(scenario, cfg.variant, config=cfg)
    episode_options, extra = None, {}
    if cfg.simulator == "replay":  # one episode per recorded vehicle the ego can replace
        replay = env.unwrapped.simulator
        if episodes is not None and episodes > replay.n_episodes:
            note(f"{replay.recording.scenario_id} has {replay.n_episodes} vehicles tracked over the whole window; "
                 f"running {replay.n_episodes} episodes")
        episodes = min(episodes or replay.n_episodes, replay.n_episodes)
        extra["replaced_vehicles"] = [int(replay.recording.ids[i]) for i in replay.recording.tracked[:episodes]]

        def episode_options(k: int) -> dict:
            return {"ego_vehicle": k}
    if cfg.simulator == "highway-env":  # the stock env's config keys the adapter changed, and why

        extra["highway_env"] = config_record(stock_env_id(scenario), cfg.dt)
    extra = {**setup.config_entries(), "config_file": str(config) if isinstance(config, (str, pathlib.Path)) else None,
             **extra}
    callback = None if on_episode is None else (lambda k, ep: on_episode(k, ep.summary()))
    resumed = None if on_resume is None else (lambda done: on_resume(done, episodes))
    with tempfile.TemporaryDirectory(prefix="tendency-evaluate-") if out is None else _nullcontext(out) as where:
        try:
            metrics = run_evaluation(agent=setup.agent, env=env, scenario_config=cfg,
                                     planner_config=setup.planner_config, episodes=episodes, seed=seed,
                                     out=pathlib.Path(where) / "run" if out is None else out, extra_config=extra,
                                     on_episode=callback, final_entries=setup.metrics_entries,
                                     episode_options=episode_options, recipe=recipe, jobs=jobs,
                                     ray_address=ray_address, on_resume=resumed)
        finally:
            env.close()
    return EvaluationResult.from_metrics(metrics, out)


class _nullcontext:
    def __init__(self, value):
        self.value = value

    def __enter__(self):
        return self.value

    def __exit__(self, *exc):
        return False


# --- train --------------------------------------------------------------------------------------------
def train(scenario: str = "dense-highway", variant: str = "default", *, steps: int | None = None,
          seeds: tuple[int, ...] | list[int] = (0,), out: str | pathlib.Path,
          config: str | pathlib.Path | Mapping[str, Any] | None = None, agent: str = "tendency", jobs: int = 1,
          ray_address: str | None = None, show_progress: bool = False) -> TrainingResult:
    """Train a policy: what ``tendency train`` runs (checkpoints, episodes.csv, training_summary.json per seed).

    :param scenario: the scenario to train on (not a replay)
    :param variant: one of its variants
    :param steps: the step budget per seed; default the config's (``training.total_steps``)
    :param seeds: the training seeds (each in its own ``seed_K/``)
    :param out: the new run directory (new or empty); :func:`resume_training` continues an interrupted one
    :param config: a training config file (path) or its content (``training:``, ``sac:``, ``scenario:``, ... sections)
    :param agent: ``"tendency"`` (the planner steered by a learned tendency) or ``"sac-e2e"`` (the end-to-end baseline)
    :param jobs: seeds in parallel as Ray tasks
    :param ray_address: train the seeds on the Ray cluster at this address (its run directory on a shared disk)
    :param show_progress: show a progress bar per seed (on stderr)
    :return: a :class:`TrainingResult`; ``TendencyAgent.from_model(result.out)`` drives its best seed
    """
    out = _path(out, "out")
    if out is None:
        raise ConfigError("--out: required (the run directory)")
    if not isinstance(seeds, (tuple, list)) or not all(isinstance(s, int) and not isinstance(s, bool)
                                                        for s in seeds):
        raise ConfigError(f"--seeds: a tuple of integers, got {seeds!r}")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int)):
        raise ConfigError(f"--steps: an integer >= 1, got {steps!r}")
    check_jobs(jobs, ray_address)
    check_out_dir(out)
    if isinstance(config, (str, pathlib.Path)):
        overrides = read_training_file(config)
    else:
        overrides = _sections(config, TRAINING_SECTIONS)
    spec = training.resolve_run(scenario=scenario, variant=variant, steps=steps, seeds=tuple(seeds),
                                overrides=overrides,
                                config_file=str(config) if isinstance(config, (str, pathlib.Path)) else None,
                                agent=agent)
    training.start_run(out, spec)
    return _run_training(out, spec, jobs, ray_address, show_progress)


def resume_training(run: str | pathlib.Path, *, jobs: int = 1, ray_address: str | None = None,
                    show_progress: bool = False) -> TrainingResult:
    """Continue an interrupted training run from its checkpoints (``tendency train --resume``), bit for bit.

    :param run: the run directory
    :param jobs: seeds in parallel as Ray tasks
    :param ray_address: train the seeds on the Ray cluster at this address
    :param show_progress: show a progress bar per seed (on stderr)
    :return: a :class:`TrainingResult`
    """
    run = _path(run, "run")
    check_jobs(jobs, ray_address)
    spec = training.load_run(run)
    training.validate_resume(run, spec)
    return _run_training(run, spec, jobs, ray_address, show_progress)


def _run_training(out: pathlib.Path, spec, jobs: int, ray_address: str | None, show_progress: bool) -> TrainingResult:
    result = training.run_seeds(out, spec, jobs=jobs, ray_address=ray_address, show_progress=show_progress)
    return TrainingResult(out=out, summaries=dict(result["summaries"]), interrupted=list(result["interrupted"]))


# --- stress -------------------------------------------------------------------------------------------
def stress(agent: str = "tendency", families: list[str] | str | None = None, *, episodes_per_family: int = 1,
           seed: int = 0, out: str | pathlib.Path | None = None, jobs: int = 1, ray_address: str | None = None,
           checkpoint: str | pathlib.Path | None = None, duration: float | None = None,
           fault_rate: float | None = None, prediction: str | None = None,
           config: str | pathlib.Path | Mapping[str, Any] | None = None,
           on_episode: Callable[[dict], None] | None = None) -> StressResult:
    """The stress suite: what ``tendency stress`` runs (sampled hazards, injected solver faults).

    :param agent: ``"tendency"`` (``checkpoint`` or the shipped model), ``"mpc"`` or ``"sac-e2e"``
    :param families: family names (a list, or comma-separated as ``--families``); None: every family
    :param episodes_per_family: episodes of each family
    :param seed: the run seed
    :param out: the run directory (new, or a stress run of the same settings: its missing episodes are driven, so
        a run grows by asking for more episodes); None: a temporary directory that is removed afterwards
    :param jobs: episodes in parallel as Ray tasks
    :param ray_address: run the episodes on the Ray cluster at this address (``"auto"`` or ``HOST:PORT``)
    :param checkpoint: the trained policy of ``tendency`` or ``sac-e2e`` (default the shipped model)
    :param duration: the episode length [s] (default 20 s)
    :param fault_rate: the injected solver-fault rate per call (default 0.1)
    :param prediction: the planner's lateral prediction (``planner.lateral_prediction``), over ``config``'s
    :param config: a config file (path) or its content: its ``planner:`` section
    :param on_episode: called with each finished episode's record
    :return: a :class:`StressResult`
    """
    seed = _seed(seed, "--seed")
    episodes_per_family = _count(episodes_per_family, "--episodes-per-family")
    out = _path(out, "out")
    if isinstance(families, str):
        families = [f.strip() for f in families.split(",") if f.strip()]
    chosen = family_list(list(families) if families is not None else None)
    duration = STRESS_DURATION_S if duration is None else duration
    fault_rate = DEFAULT_FAULT_RATE if fault_rate is None else fault_rate
    planner = dict(_sections(config, ("planner",)).get("planner") or {})
    if prediction is not None:
        planner["lateral_prediction"] = prediction
    # the planner section and the episode length checked before the run directory exists (one line)
    resolve_configs(*BASE_SCENARIO, duration_s=duration, sections={"planner": planner})
    if checkpoint is not None and agent not in (TENDENCY, END_TO_END):
        raise ConfigError(f"--checkpoint: only applies to --agent {TENDENCY} or {END_TO_END}")
    choice = AgentChoice(agent, str(_path(checkpoint, "checkpoint")) if checkpoint is not None else None,
                         tuple(planner.items()))
    request = dict(choice=choice, families_=chosen, episodes_per_family=episodes_per_family, seed=seed,
                   duration_s=duration, fault_rate=fault_rate)
    return _run_stress(request, out, jobs, ray_address, on_episode)


def resume_stress(run: str | pathlib.Path, *, jobs: int = 1, ray_address: str | None = None,
                  on_episode: Callable[[dict], None] | None = None) -> StressResult:
    """Continue an interrupted stress run with the settings it was started with (``tendency stress --resume``):
    only the episodes without a record are driven.

    :param run: the run directory
    :param jobs: episodes in parallel as Ray tasks
    :param ray_address: run the episodes on the Ray cluster at this address
    :param on_episode: called with each finished episode's record
    :return: a :class:`StressResult` over every episode of the run
    """
    run = _path(run, "run")
    return _run_stress(resume_request(run), run, jobs, ray_address, on_episode)


def _run_stress(request: dict, out: pathlib.Path | None, jobs: int, ray_address: str | None,
                on_episode: Callable[[dict], None] | None) -> StressResult:
    options = dict(jobs=jobs, address=ray_address, on_episode=on_episode)
    if out is None:
        with tempfile.TemporaryDirectory(prefix="tendency-stress-") as where:
            content = run_stress(**request, out=pathlib.Path(where) / "run", **options)
    else:
        content = run_stress(**request, out=out, **options)
    return StressResult(total=content["total"], families=content["families"], stress=content, out=out)


@dataclass(frozen=True)
class FalsifyResult:
    """A falsification: ``falsify.json``'s content."""

    total: dict[str, Any]  # over every searched episode: collisions, at_fault_collisions, min_distance_m, ...
    families: dict[str, dict[str, Any]]  # the same per family, with the worst parameters and case file
    falsify: dict[str, Any]  # the whole falsify.json
    out: pathlib.Path  # the run directory (its cases/ replay with evaluate --case)


def falsify(agent: str = "tendency", families: list[str] | str | None = None, *, budget: int = 20, seed: int = 0,
            out: str | pathlib.Path, jobs: int = 1, checkpoint: str | pathlib.Path | None = None,
            duration: float | None = None, sampler: str = "cmaes", batch: int | None = None,
            stress: str | pathlib.Path | None = None, config: str | pathlib.Path | Mapping[str, Any] | None = None,
            on_trial: Callable[[dict], None] | None = None) -> FalsifyResult:
    """Search the stress families' parameter boxes for the worst episodes (Optuna): what ``tendency falsify`` runs.

    :param agent: ``"tendency"``, ``"mpc"`` or ``"sac-e2e"``
    :param families: family names (a list, or comma-separated); None: every family the agent can be searched on
    :param budget: searched episodes per family
    :param seed: the run seed (the sampler's and the episodes')
    :param out: the new run directory (``falsify.json``, ``falsify.md``, ``cases/``)
    :param jobs: episodes in parallel as Ray tasks (a batch of trials at a time)
    :param checkpoint: the trained policy of ``tendency`` or ``sac-e2e`` (default the shipped model)
    :param duration: the episode length [s] (default 20 s)
    :param sampler: ``"cmaes"`` (Optuna's CMA-ES) or ``"tpe"``
    :param batch: trials asked of the sampler at a time (default the module's)
    :param stress: a random suite's ``stress.json`` (or its run directory) to set beside the search
    :param config: a config file (path) or its content: its ``planner:`` section
    :param on_trial: called with each trial's record
    :return: a :class:`FalsifyResult`
    """
    from tendency.stress.falsify import DEFAULT_BATCH, default_families, read_stress_json, run_falsify
    from tendency.stress.families import STRESS_DURATION_S

    seed = _seed(seed, "--seed")
    out = _path(out, "out")
    if out is None:
        raise ConfigError("--out: required (the run directory)")
    duration = STRESS_DURATION_S if duration is None else duration
    if isinstance(families, str):
        families = [f.strip() for f in families.split(",") if f.strip()]
    chosen = family_list(list(families)) if families else default_families(agent, duration)
    planner = dict(_sections(config, ("planner",)).get("planner") or {})
    if checkpoint is not None and agent not in (TENDENCY, END_TO_END):
        raise ConfigError(f"--checkpoint: only applies to --agent {TENDENCY} or {END_TO_END}")
    choice = AgentChoice(agent, str(_path(checkpoint, "checkpoint")) if checkpoint is not None else None,
                         tuple(planner.items()))
    content = run_falsify(choice, chosen, budget=budget, seed=seed, out=out, duration_s=duration, sampler=sampler,
                          batch=DEFAULT_BATCH if batch is None else batch, jobs=jobs,
                          stress=read_stress_json(stress), on_trial=on_trial)
    return FalsifyResult(total=content["total"], families=content["families"], falsify=content, out=out)


# --- evolve -------------------------------------------------------------------------------------------
def evolve(model: str | pathlib.Path, scenario: str = "dense-highway", variant: str = "default", *, episodes: int,
           seed: int = 0, out: str | pathlib.Path, simulator: str | None = None,
           config: str | pathlib.Path | None = None, duration: float | None = None,
           on_episode: Callable[[str, int, dict], None] | None = None,
           on_arm: Callable[[str, int], None] | None = None,
           on_note: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Self-evolution measured: ``model`` drives the same episodes frozen and learning online (SAC on the
    planner's own transitions), paired; what ``tendency evolve`` runs. An unfinished run in ``out`` continues.

    :param model: the trained tendency (whatever ``--checkpoint`` accepts: an exported model, a run, a checkpoint)
    :param scenario: the traffic it drives (one it was not trained on, to measure self-evolution)
    :param variant: its variant
    :param episodes: episodes per arm
    :param seed: the run seed (both arms meet the same episodes)
    :param out: the run directory (``evolve.json``, ``evolve.md``, the figure, the evolved model)
    :param simulator: the backend, as ``--simulator``
    :param config: a config file with ``scenario:`` / ``planner:`` sections
    :param duration: the episode length [s]; default the scenario's
    :param on_episode: called ``(arm, k, summary)`` after each episode driven
    :param on_arm: called ``(arm, already_done)`` before each arm
    :param on_note: called with each note on the run's settings
    :return: the content of ``evolve.json``
    """
    from tendency.evaluation.evolve import EvolveSpec, prepare, run

    out = _path(out, "out")
    if out is None:
        raise ConfigError("--out: required (the run directory)")
    spec = EvolveSpec(model=pathlib.Path(model), scenario=scenario, episodes=episodes, seed=seed, variant=variant,
                      simulator=simulator, config=None if config is None else pathlib.Path(config),
                      duration_s=duration)
    prepared = prepare(spec, out)  # everything checked; nothing written yet
    for text in prepared.notes:
        (on_note or (lambda _: None))(text)
    callback = None if on_episode is None else (lambda arm, k, ep: on_episode(arm, k, ep.summary()))
    return run(prepared, on_episode=callback, on_arm=on_arm)


# --- reproduce ----------------------------------------------------------------------------------------
def reproduce(preset: str = "quick", *, out: str | pathlib.Path, seed: int = 0, jobs: int = 1,
              scenario: str = "dense-highway", variant: str = "paper", retrain: bool = False,
              show_progress: bool = False) -> ReproduceResult:
    """The paper's comparison (MPC, SAC end-to-end, the learned tendency), as ``tendency reproduce`` runs it.

    :param preset: the budget preset (``"quick"``, ...; docs/reproduce.md)
    :param out: the reproduction directory (new, or an unfinished one of the same request, which is continued)
    :param seed: the run seed
    :param jobs: jobs in parallel
    :param scenario: the scenario compared on
    :param variant: its variant
    :param retrain: train the policies anew instead of using the shipped models
    :param show_progress: show the progress bar (on stderr)
    :return: a :class:`ReproduceResult`
    """
    out = _path(out, "out")
    if out is None:
        raise ConfigError("out: required (the reproduction directory)")
    request = Request(preset=preset, scenario=scenario, variant=variant, retrain=bool(retrain), seed=_seed(seed))
    done = run_reproduce(request, out, jobs=jobs, show_progress=show_progress)
    return ReproduceResult(comparison=done["comparison"], report=pathlib.Path(done["report"]), out=out)


# --- any highway-env env ------------------------------------------------------------------------------
def drive(env, agent: Any = "mpc", *, episodes: int = 1, seed: int | None = None,
          duration: float | None = None, on_step: Callable[[Any, Any], None] | None = None) -> EvaluationResult:
    """Drive a highway-env environment the caller made (``gymnasium.make("highway-fast-v0")``, with its own
    ``config``) with an agent, reading its road and vehicles each step
    (:class:`~tendency.scenarios.stock_highway.StockHighwaySimulator`).

    For the drive the env is switched to what a 10 Hz continuous controller needs (``ContinuousAction``,
    ``policy_frequency`` 10, a matching ``simulation_frequency``); its own values are put back afterwards (they
    apply from its next ``reset``). The env is not closed.

    :param env: a highway-env env (``AbstractEnv`` with ``.road`` and ``.vehicle``; ``highway-v0``,
        ``highway-fast-v0`` or ``merge-v0`` made with its stock actions, possibly wrapped)
    :param agent: ``"mpc"``, ``"tendency"`` (the shipped network through a lane window) or an agent object
    :param episodes: how many episodes
    :param seed: each episode's seed derives from it (the env's ``reset(seed=...)``); None: a random one,
        recorded in ``result.metrics["seed"]``
    :param duration: the episode's time limit [s]; default the env's ``duration``
    :param on_step: called ``(scene, decision)`` after each step
    :return: an :class:`EvaluationResult` (``out`` None; ``episodes[k]["highway_env"]``: highway-env's own
        return and crash)
    """
    import numpy as np

    base = getattr(env, "unwrapped", env)
    if not (hasattr(base, "road") and hasattr(base, "vehicle") and callable(getattr(base, "configure", None))):
        raise ConfigError(f"env: a highway-env environment (with .road, .vehicle and .configure), got "
                          f"{type(base).__name__}")
    env_id = getattr(getattr(base, "spec", None), "id", None) or getattr(getattr(env, "spec", None), "id", None)
    if env_id not in STOCK_ENV_IDS:
        raise ConfigError(f"env: '{env_id}' is not a highway-env environment whose road the adapter reads; allowed: "
                          f"{', '.join(STOCK_ENV_IDS)}")
    episodes = _count(episodes, "episodes")
    seed = int(np.random.SeedSequence().entropy % 2**32) if seed is None else _seed(seed)
    scenario = PREFIX + env_id
    own = {k: base.config[k] for k in ("action", "policy_frequency", "simulation_frequency")}
    setup, _ = _agent_setup(agent, tendency=None, checkpoint=None, seed=seed, scenario=scenario, variant="default",
                            duration=duration, settings={}, sections={})
    cfg = stock_config(setup.scenario_config, env_config=dict(base.config))
    if isinstance(agent, str) and cfg.n_lanes != setup.scenario_config.n_lanes:
        raise ConfigError(f"env: config lanes_count {cfg.n_lanes} differs from {env_id}'s default "
                          f"{setup.scenario_config.n_lanes}; drive it with an agent object built for "
                          f"{cfg.n_lanes} lanes (n_lanes={cfg.n_lanes})")
    wrapped = StockHighwayEnv(cfg, simulator=StockHighwaySimulator(cfg, env=env))
    logs = []
    try:
        for ep_seed in episode_seeds(seed, episodes):
            logs.append(run_episode(wrapped, _Observed(setup.agent, on_step) if on_step else setup.agent, ep_seed))
    finally:
        base.configure(own)
    metrics = {"agent": getattr(setup.agent, "name", type(setup.agent).__name__), "scenario": scenario,
               "env_id": env_id, "seed": seed, **aggregate(logs)}
    return EvaluationResult.from_metrics(metrics, None)


class _Observed:
    """An agent that also reports each step to ``on_step(scene, decision)``."""

    def __init__(self, agent, on_step) -> None:
        self.agent, self.on_step = agent, on_step
        self.name = getattr(agent, "name", type(agent).__name__)

    def reset(self) -> None:
        self.agent.reset()

    def act(self, scene):
        decision = self.agent.act(scene)
        self.on_step(scene, decision)
        return decision


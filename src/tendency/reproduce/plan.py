"""What a reproduction runs: the presets, the agents, and the resolved plan of jobs (``DIR/reproduce.yaml``).

A plan is a list of :class:`Job` s, each writing one directory ``DIR/jobs/NAME`` with the existing commands'
functions (``tendency train`` / ``tendency evaluate``), plus the models the evaluations drive with:

- ``main-*``: the learned tendency, ``mpc``, ``sac-e2e``, the greedy rule and the tendency-0 ablation on the
  main scenario (``--scenario``/``--variant``), every agent on the same episode seeds;
- ``static-obstacles-*``, ``blocked-*``: the weave and the blocked stop, greedy tendency and MPC;
  ``cut-in-*``: greedy tendency, tendency 0 (yield) and MPC. The learned networks are trained on
  ``dense-highway`` and refuse another scenario's state (:func:`tendency.learning.harness.checkpoint.check_compatible`),
  so these scenarios are driven by the rule that the learner is rewarded to follow;
- ``density-NN-*``: MPC, greedy and learned on ``dense-highway``/``paper`` with ``scenario.n_traffic = NN``
  (the point at the variant's own count is the ``main-*`` job when the main run is that scenario);
- ``train-*`` (``--retrain`` only): the tendency and ``sac-e2e`` learners with the preset's budget, whose
  runs the evaluations then use instead of the shipped models.

Nothing here imports the simulator, the planner or torch at module level: the CLI imports the preset names.
"""
from __future__ import annotations

import dataclasses
import hashlib
import pathlib
from dataclasses import dataclass, field
from typing import Any

from tendency.config import to_dict
from tendency.errors import ConfigError
from tendency.names import END_TO_END, MPC, TENDENCY

TENDENCY_LEARNER, E2E_LEARNER = TENDENCY, END_TO_END  # the two learners a reproduction trains
DENSITY_SCENARIO, DENSITY_VARIANT = "dense-highway", "paper"
SHARED_EPISODE = 0  # the episode every per-episode figure and video shows (the same seed for every agent)
STEP_S = 0.1  # [s] policy step of every scenario (ScenarioConfig.dt), for cost estimates


@dataclass(frozen=True)
class Preset:
    """Episode counts, durations and training budgets of one reproduction. ``None`` durations are the
    scenario's own (80 s)."""

    name: str
    episodes: int  # the main comparison, per agent
    duration_s: float | None
    scenario_episodes: int  # static-obstacles, blocked, cut-in, per agent
    scenario_duration_s: float | None
    density_counts: tuple[int, ...]  # scenario.n_traffic of the density sweep
    density_episodes: int
    density_duration_s: float | None
    tendency_steps: int  # --retrain budgets: steps per seed and number of seeds (seeds 0 .. n-1)
    tendency_seeds: int
    e2e_steps: int
    e2e_seeds: int
    training: dict[str, dict[str, Any]] = field(default_factory=dict)  # learner -> config-file sections
    video_s: float = 10.0  # [s] of the shared episode per GIF
    video_fps: int = 5


PRESETS: dict[str, Preset] = {
    # quick: full-length episodes for the main comparison (in 30 s the ego hardly meets the traffic it would
    # overtake, and every agent drives alike), fewer of them and shorter elsewhere
    "quick": Preset("quick", episodes=5, duration_s=None, scenario_episodes=2, scenario_duration_s=40.0,
                    density_counts=(8, 16, 24, 32), density_episodes=3, density_duration_s=60.0,
                    tendency_steps=2_000, tendency_seeds=1, e2e_steps=5_000, e2e_seeds=1),
    "paper": Preset("paper", episodes=30, duration_s=None, scenario_episodes=10, scenario_duration_s=None,
                    density_counts=(8, 12, 16, 20, 24), density_episodes=10, density_duration_s=None,
                    tendency_steps=10_000, tendency_seeds=5, e2e_steps=300_000, e2e_seeds=1,
                    # configs/sac_e2e.yaml: a 30x longer run checkpoints and logs less often
                    training={E2E_LEARNER: {"training": {"checkpoint_every": 10_000, "log_every": 1_000}}}),
}


@dataclass(frozen=True)
class AgentKind:
    """One column of the comparison: how ``tendency evaluate`` is asked for it."""

    key: str
    label: str
    agent: str  # --agent
    tendency: float | str | None = None  # --tendency
    learner: str | None = None  # drives with a trained model of this learner
    ms_per_step: float = 12.0  # [ms] measured on the 2-core reference machine (cost estimate only)


AGENTS: dict[str, AgentKind] = {a.key: a for a in (
    AgentKind("learned", "learned tendency (SAC + NMPC)", TENDENCY, learner=TENDENCY_LEARNER, ms_per_step=21.0),
    AgentKind(MPC, "MPC", MPC, ms_per_step=12.0),
    AgentKind(END_TO_END, "SAC end-to-end", END_TO_END, learner=E2E_LEARNER, ms_per_step=8.0),
    AgentKind("greedy", "greedy tendency (rule)", TENDENCY, tendency="greedy", ms_per_step=14.0),
    AgentKind("tendency-0", "tendency 0 (middle lane)", TENDENCY, tendency=0.0, ms_per_step=10.0),
)}
MAIN_AGENTS = ("learned", MPC, END_TO_END, "greedy", "tendency-0")
THREE_AGENTS = ("learned", MPC, END_TO_END)  # the paper's three columns
# (group, scenario, variant, agents) of the scenarios beyond the main comparison
SCENARIO_GROUPS = (("static-obstacles", "static-obstacles", "default", ("greedy", "mpc")),
                   ("blocked", "static-obstacles", "blocked", ("greedy", "mpc")),
                   ("cut-in", "cut-in", "default", ("greedy", "tendency-0", "mpc")))
DENSITY_AGENTS = ("mpc", "greedy", "learned")
TRAIN_MS_PER_STEP = {TENDENCY_LEARNER: 24.0, E2E_LEARNER: 15.0}  # [ms] cost estimates


@dataclass(frozen=True)
class Job:
    """One sub-directory of the reproduction: a training run or an evaluation run."""

    name: str
    kind: str  # "train" | "evaluate"
    group: str  # "train", "main", a SCENARIO_GROUPS name, or "density"
    scenario: str
    variant: str
    agent: str = ""  # evaluate: an AGENTS key; train: the learner
    seed: int = 0  # evaluate: the run seed (episode seeds derive from it)
    episodes: int = 0
    duration_s: float | None = None
    n_traffic: int | None = None  # scenario.n_traffic override (density sweep)
    model: str | None = None  # evaluate: key into Plan.models
    steps: int = 0  # train: steps per seed
    seeds: tuple[int, ...] = ()  # train
    overrides: dict[str, Any] = field(default_factory=dict)  # train: config-file sections

    @property
    def units(self) -> int:
        """What the progress bar counts for this job: episodes, or seeds of a training run."""
        return len(self.seeds) if self.kind == "train" else self.episodes

    def cost_s(self) -> float:
        """Estimated seconds on the reference machine (progress-bar weights only)."""
        if self.kind == "train":
            return self.steps * len(self.seeds) * TRAIN_MS_PER_STEP[self.agent] / 1e3
        steps = (self.duration_s or 80.0) / STEP_S
        return self.episodes * steps * AGENTS[self.agent].ms_per_step / 1e3


@dataclass(frozen=True)
class Request:
    """What the user asked for (the flags of ``tendency reproduce``)."""

    preset: str = "quick"
    scenario: str = "dense-highway"
    variant: str = "paper"
    retrain: bool = False
    seed: int = 0

    def command(self, out: pathlib.Path, jobs: int = 1) -> str:
        """The canonical command line that runs this request."""
        flags = [f"--preset {self.preset}", f"--scenario {self.scenario}", f"--variant {self.variant}",
                 f"--seed {self.seed}", *(["--retrain"] if self.retrain else []),
                 *([f"--jobs {jobs}"] if jobs != 1 else []), f"--out {out}"]
        return "tendency reproduce " + " ".join(flags)


@dataclass(frozen=True)
class Plan:
    request: Request
    preset: Preset
    models: dict[str, dict[str, Any]]  # "learner/scenario/variant" -> where the model comes from
    jobs: tuple[Job, ...]
    density: dict[int, dict[str, str]]  # n_traffic -> agent -> job name
    shared_episode: int = SHARED_EPISODE

    def job(self, name: str) -> Job:
        return next(j for j in self.jobs if j.name == name)

    def group(self, group: str) -> dict[str, Job]:
        """The evaluation jobs of one group, by agent key."""
        return {j.agent: j for j in self.jobs if j.kind == "evaluate" and j.group == group}

    def identity(self) -> dict[str, Any]:
        """What makes two reproductions the same one (compared on resume; not the command or --jobs)."""
        return {"request": to_dict(self.request), "preset": to_dict(self.preset), "models": to_dict(self.models),
                "shared_episode": self.shared_episode, "jobs": [to_dict(j) for j in self.jobs],
                "density": {int(k): dict(v) for k, v in self.density.items()}}

    @classmethod
    def from_identity(cls, data: dict[str, Any]) -> Plan:
        try:
            jobs = tuple(Job(**{**j, "seeds": tuple(j["seeds"])}) for j in data["jobs"])
            preset = Preset(**{**data["preset"], "density_counts": tuple(data["preset"]["density_counts"])})
            return cls(request=Request(**data["request"]), preset=preset, models=dict(data["models"]), jobs=jobs,
                       density={int(k): dict(v) for k, v in data["density"].items()},
                       shared_episode=int(data["shared_episode"]))
        except (KeyError, TypeError, AttributeError) as exc:
            raise ConfigError(f"reproduce.yaml: not a reproduction plan (missing or bad {exc})") from None


def build_plan(request: Request, preset: Preset | None = None) -> Plan:
    """Validate the request and resolve every job and model; writes nothing. ``preset`` overrides the named
    one (tests use tiny budgets)."""
    from tendency.resolve import resolve_scenario_config

    if preset is None:
        if request.preset not in PRESETS:
            raise ConfigError(f"--preset: unknown preset '{request.preset}'; allowed: {', '.join(PRESETS)}")
        preset = PRESETS[request.preset]
    if request.seed < 0:
        raise ConfigError(f"--seed: must be >= 0, got {request.seed}")
    variant = resolve_scenario_config(request.scenario, request.variant).variant
    request = dataclasses.replace(request, variant=variant)
    density_n = resolve_scenario_config(DENSITY_SCENARIO, DENSITY_VARIANT).n_traffic
    models: dict[str, dict[str, Any]] = {}
    jobs: list[Job] = []

    def model(learner: str, scenario: str, variant: str) -> str:
        key = f"{learner}/{scenario}/{variant}"
        if key not in models:
            if request.retrain:
                train = _train_job(preset, learner, scenario, variant)
                jobs.insert(sum(j.kind == "train" for j in jobs), train)
                models[key] = {"source": "train", "job": train.name}
            else:
                models[key] = _shipped(learner, scenario, variant)
        return key

    def evaluate(name: str, group: str, agent: str, scenario: str, variant: str, episodes: int,
                 duration_s: float | None, n_traffic: int | None = None) -> str:
        kind = AGENTS[agent]
        key = model(kind.learner, scenario, variant) if kind.learner else None
        jobs.append(Job(name=name, kind="evaluate", group=group, scenario=scenario, variant=variant, agent=agent,
                        seed=request.seed, episodes=episodes, duration_s=duration_s, n_traffic=n_traffic, model=key))
        return name

    for agent in MAIN_AGENTS:
        evaluate(f"main-{agent}", "main", agent, request.scenario, variant, preset.episodes, preset.duration_s)
    for group, scenario, group_variant, agents in SCENARIO_GROUPS:
        for agent in agents:
            evaluate(f"{group}-{agent}", group, agent, scenario, group_variant, preset.scenario_episodes,
                     preset.scenario_duration_s)
    same_as_main = ((request.scenario, variant) == (DENSITY_SCENARIO, DENSITY_VARIANT)
                    and (preset.density_episodes, preset.density_duration_s) == (preset.episodes, preset.duration_s))
    density: dict[int, dict[str, str]] = {}
    for n in preset.density_counts:
        density[n] = {}
        for agent in DENSITY_AGENTS:
            if same_as_main and n == density_n:
                density[n][agent] = f"main-{agent}"
            else:
                density[n][agent] = evaluate(f"density-{n:02d}-{agent}", "density", agent, DENSITY_SCENARIO,
                                             DENSITY_VARIANT, preset.density_episodes, preset.density_duration_s,
                                             n_traffic=n)
    return Plan(request=request, preset=preset, models=models, jobs=tuple(jobs), density=density)


def _train_job(preset: Preset, learner: str, scenario: str, variant: str) -> Job:
    steps, n_seeds = ((preset.tendency_steps, preset.tendency_seeds) if learner == TENDENCY_LEARNER
                      else (preset.e2e_steps, preset.e2e_seeds))
    return Job(name=f"train-{learner}-{scenario}-{variant}", kind="train", group="train", scenario=scenario,
               variant=variant, agent=learner, steps=steps, seeds=tuple(range(n_seeds)),
               overrides=dict(preset.training.get(learner, {})))


def _shipped(learner: str, scenario: str, variant: str) -> dict[str, Any]:
    """The shipped model's record: its name and the hash of its policy (a changed model is another reproduction)."""
    from tendency import models

    name = models.SHIPPED.get((learner, scenario, variant))
    if name is None:
        raise ConfigError(f"reproduce: no shipped {learner} model for {scenario}, variant {variant}; "
                          f"use --retrain to train one")
    try:
        path = models.shipped_model(learner, scenario, variant)
    except ConfigError:
        raise ConfigError(f"reproduce: the shipped model '{name}' is missing (no policy.zip in "
                          f"'{models.models_dir() / name}'); use --retrain to train one") from None
    return {"source": "shipped", "name": name, "sha256": file_sha256(path / "policy.zip")}


def model_path(plan: Plan, key: str, root: pathlib.Path) -> pathlib.Path:
    """Where the model ``key`` is: the shipped model's directory or the training job's run directory."""
    from tendency import models

    entry = plan.models[key]
    if entry["source"] == "train":
        return root / "jobs" / entry["job"]
    return models.models_dir() / entry["name"]


def file_sha256(path: pathlib.Path) -> str:
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()

"""What a training run is: its resolved spec, its directory, and how it is started, reloaded and resumed.

Run layout (``DIR``)::

    config.yaml                    resolved: agent, scenario, seeds, steps, learning / scenario / planner settings
    learning_curve.png, .csv       mean ± std over seeds of the moving-average return (after all seeds)
    seed_K/checkpoint.zip          see tendency.learning.harness.checkpoint; every checkpoint_every steps and on a signal
    seed_K/progress.csv            SB3 logger: rollout/, train/, safety/, time/ every log_every steps
    seed_K/tb/                     the same scalars for TensorBoard
    seed_K/episodes.csv            one row per training episode
    seed_K/training_summary.json   when the seed is done
"""
from __future__ import annotations

import dataclasses
import pathlib
import platform
from dataclasses import dataclass
from typing import Any

from tendency import __version__
from tendency.config import from_dict, to_dict, write_yaml
from tendency.errors import ConfigError

from tendency.learning.config import LEARNING_SECTIONS, TRAINING_SECTIONS, LearningConfig, learning_config_from
from tendency.names import LEARNED_AGENTS, TENDENCY
from tendency.config import read_yaml
from tendency.planning.config import PlannerConfig
from tendency.resolve import check_sections, resolve_configs
from tendency.scenarios import SCENARIOS, ScenarioConfig


@dataclass(frozen=True)
class RunSpec:
    """A resolved training run: everything needed to (re)build it; saved as ``DIR/config.yaml``."""

    scenario: str
    variant: str
    seeds: tuple[int, ...]
    learning: LearningConfig
    scenario_config: Any  # ScenarioConfig (training episode length applied)
    planner_config: Any  # PlannerConfig
    config_file: str | None = None
    agent: str = TENDENCY  # the learner (tendency.learning.learners)

    @property
    def total_steps(self) -> int:
        return self.learning.training.total_steps

    def to_yaml_dict(self) -> dict[str, Any]:
        return {
            "command": "train",
            "agent": self.agent,
            "scenario": self.scenario,
            "variant": self.variant,
            "steps": self.total_steps,
            "seeds": list(self.seeds),
            "config_file": self.config_file,
            "learning": to_dict(self.learning),
            "scenario_config": self.scenario_config.to_dict(),
            "planner_config": to_dict(self.planner_config),
            "versions": versions(),
        }

    @classmethod
    def from_yaml_dict(cls, data: dict[str, Any], where: str) -> RunSpec:
        try:
            return cls(scenario=str(data["scenario"]), variant=str(data["variant"]),
                       seeds=tuple(int(s) for s in data["seeds"]),
                       learning=learning_config_from(data["learning"]),
                       scenario_config=ScenarioConfig.from_dict(data["scenario_config"]),
                       planner_config=from_dict(PlannerConfig, data["planner_config"], where="planner_config"),
                       config_file=data.get("config_file"),
                       agent=str(data.get("agent", TENDENCY)))  # runs from before --agent trained the tendency
        except (KeyError, TypeError) as exc:
            raise ConfigError(f"{where}: not a training run's config.yaml (missing or bad {exc})") from None


def resolve_run(*, scenario: str, variant: str = "default", steps: int | None = None,
                seeds: tuple[int, ...] = (0,), overrides: dict[str, Any] | None = None,
                config_file: str | None = None, agent: str = TENDENCY) -> RunSpec:
    """Validate the inputs of ``tendency train`` and resolve every setting (nothing is written).

    ``overrides`` is the config file's content; the scenario and planner follow
    :func:`tendency.resolve.resolve_configs` with the training episode length.
    """
    if agent not in LEARNED_AGENTS:
        raise ConfigError(f"--agent: unknown agent '{agent}'; allowed: {', '.join(LEARNED_AGENTS)}")

    if scenario in SCENARIOS and "replay" in SCENARIOS[scenario].simulators:
        trainable = [name for name, spec in SCENARIOS.items() if "replay" not in spec.simulators]
        raise ConfigError(f"--scenario {scenario}: recorded traffic does not react, so a policy is not trained on "
                          f"it; allowed: {', '.join(sorted(trainable))}")
    overrides = check_sections(overrides or {}, TRAINING_SECTIONS)
    if not seeds:
        raise ConfigError("--seeds: give at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds: repeated seed in {list(seeds)}")
    if any(s < 0 for s in seeds):
        raise ConfigError(f"--seeds: seeds must be >= 0, got {list(seeds)}")
    learning_data = {k: v for k, v in overrides.items() if k in LEARNING_SECTIONS}
    if steps is not None:
        if steps < 1:
            raise ConfigError(f"--steps: must be >= 1, got {steps}")
        learning_data = {**learning_data, "training": {**(learning_data.get("training") or {}), "total_steps": steps}}
    learning = learning_config_from(learning_data)
    configs = resolve_configs(scenario, variant, duration_s=learning.training.episode_duration_s,
                              sections=overrides, allowed_sections=TRAINING_SECTIONS)
    return RunSpec(scenario=scenario, variant=configs.scenario_config.variant, seeds=tuple(seeds),
                   learning=learning, scenario_config=configs.scenario_config,
                   planner_config=configs.planner_config, config_file=config_file, agent=agent)


def with_steps(spec: RunSpec, steps: int) -> RunSpec:
    """``spec`` with another step budget (tests)."""
    training = dataclasses.replace(spec.learning.training, total_steps=steps)
    return dataclasses.replace(spec, learning=dataclasses.replace(spec.learning, training=training))


def seed_dir(out: pathlib.Path, seed: int) -> pathlib.Path:
    return out / f"seed_{seed}"


def start_run(out: pathlib.Path, spec: RunSpec) -> None:
    """Create the run directory and its resolved ``config.yaml`` (the caller checked ``out`` is new)."""
    out.mkdir(parents=True, exist_ok=True)
    write_yaml(out / "config.yaml", spec.to_yaml_dict())


def load_run(out: pathlib.Path) -> RunSpec:
    """The spec of an existing run directory (for ``--resume``)."""
    cfg_path = out / "config.yaml"
    if not out.is_dir():
        raise ConfigError(f"--resume: '{out}' is not a directory")
    if not cfg_path.is_file():
        raise ConfigError(f"--resume: '{out}' has no config.yaml; not a training run directory")
    data = read_yaml(cfg_path, what="--resume")
    if data.get("command") != "train":
        raise ConfigError(f"--resume: '{cfg_path}' is not a training run's config")
    return RunSpec.from_yaml_dict(data, str(cfg_path))


def versions() -> dict[str, str | None]:
    import stable_baselines3
    import torch

    return {"tendency": __version__, "python": platform.python_version(), "torch": str(torch.__version__),
            "stable_baselines3": str(stable_baselines3.__version__), "git": _git_revision()}


def _git_revision() -> str | None:
    """``<commit>[+dirty]`` of the source tree, if it is a git checkout (a run must be traceable to code)."""
    import subprocess

    root = pathlib.Path(__file__).resolve().parents[3]
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return (rev + ("+dirty" if dirty else "")) if rev else None

"""SAC training of the tendency network through the planner (stable-baselines3), with resumable checkpoints.

Run layout (``DIR``)::

    config.yaml                    resolved: scenario, seeds, steps, learning / scenario / planner settings
    learning_curve.png, .csv       mean ± std over seeds of the moving-average return (after all seeds)
    seed_K/checkpoint.zip          see tendency.learning.checkpoint; every checkpoint_every steps and on a signal
    seed_K/progress.csv            SB3 logger: rollout/, train/, safety/, time/ every log_every steps
    seed_K/tb/                     the same scalars for TensorBoard
    seed_K/episodes.csv            one row per training episode
    seed_K/training_summary.json   when the seed is done

Resume safety. A checkpoint is taken at the start of a rollout, when step ``t`` is fully done (transition
stored, gradient step taken) and nothing of step ``t + 1`` has happened; it holds everything that evolves
(networks, optimisers, replay buffer, all RNG states, the env mid-episode with the planner's warm start),
so a resumed run repeats the uninterrupted one exactly (torch deterministic, one thread).
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import logging
import math
import os
import pathlib
import platform
import random
import signal
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from tendency import __version__
from tendency.config import from_dict, to_dict, write_yaml
from tendency.errors import ConfigError
from tendency.learning import checkpoint as ckpt
from tendency.learning.config import LearningConfig, learning_config_from, sb3_ent_coef
from tendency.learning.curves import moving_average, plateau_and_convergence, write_learning_curve

log = logging.getLogger(__name__)

SUMMARY = "training_summary.json"


# ----------------------------------------------------------------------------------------------------
# What to train
# ----------------------------------------------------------------------------------------------------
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

    @property
    def total_steps(self) -> int:
        return self.learning.training.total_steps

    def to_yaml_dict(self) -> dict[str, Any]:
        return {
            "command": "train",
            "scenario": self.scenario,
            "variant": self.variant,
            "steps": self.total_steps,
            "seeds": list(self.seeds),
            "config_file": self.config_file,
            "learning": to_dict(self.learning),
            "scenario_config": self.scenario_config.to_dict(),
            "planner_config": to_dict(self.planner_config),
            "versions": _versions(),
        }

    @classmethod
    def from_yaml_dict(cls, data: dict[str, Any], where: str) -> RunSpec:
        from tendency.planning.config import PlannerConfig
        from tendency.scenarios import ScenarioConfig

        try:
            return cls(scenario=str(data["scenario"]), variant=str(data["variant"]),
                       seeds=tuple(int(s) for s in data["seeds"]),
                       learning=learning_config_from(data["learning"]),
                       scenario_config=ScenarioConfig.from_dict(data["scenario_config"]),
                       planner_config=from_dict(PlannerConfig, data["planner_config"], where="planner_config"),
                       config_file=data.get("config_file"))
        except (KeyError, TypeError) as exc:
            raise ConfigError(f"{where}: not a training run's config.yaml (missing or bad {exc})") from None


def resolve_run(*, scenario: str, variant: str = "default", steps: int | None = None,
                seeds: tuple[int, ...] = (0,), overrides: dict[str, Any] | None = None,
                config_file: str | None = None) -> RunSpec:
    """Validate the inputs of ``tendency train`` and resolve every setting (nothing is written)."""
    from tendency.evaluation.runner import planner_config_for
    from tendency.planning.config import PlannerConfig
    from tendency.scenarios import SCENARIOS, ScenarioConfig

    overrides = overrides or {}
    if scenario not in SCENARIOS:
        raise ConfigError(f"--scenario: unknown scenario '{scenario}'; allowed: {', '.join(sorted(SCENARIOS))}")
    spec = SCENARIOS[scenario]
    if variant not in spec.variants:
        raise ConfigError(f"--variant: unknown variant '{variant}' of {scenario}; allowed: {', '.join(spec.variants)}")
    if not seeds:
        raise ConfigError("--seeds: give at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds: repeated seed in {list(seeds)}")
    if any(s < 0 for s in seeds):
        raise ConfigError(f"--seeds: seeds must be >= 0, got {list(seeds)}")
    learning_data = {k: v for k, v in overrides.items() if k in ("features", "reward", "sac", "training")}
    if steps is not None:
        if steps < 1:
            raise ConfigError(f"--steps: must be >= 1, got {steps}")
        learning_data = {**learning_data, "training": {**(learning_data.get("training") or {}), "total_steps": steps}}
    learning = learning_config_from(learning_data)
    scenario_config = spec.config(variant, duration_s=learning.training.episode_duration_s)
    if overrides.get("scenario"):
        scenario_config = from_dict(ScenarioConfig, overrides["scenario"], where="scenario", base=scenario_config)
    planner_config = planner_config_for(scenario_config)
    if overrides.get("planner"):
        planner_config = from_dict(PlannerConfig, overrides["planner"], where="planner", base=planner_config)
    return RunSpec(scenario=scenario, variant=variant, seeds=tuple(seeds), learning=learning,
                   scenario_config=scenario_config, planner_config=planner_config, config_file=config_file)


def _versions() -> dict[str, str]:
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


# ----------------------------------------------------------------------------------------------------
# Building blocks
# ----------------------------------------------------------------------------------------------------
def build_env(spec: RunSpec, *, record: bool = False, seed_schedule: list[int] | None = None):
    """The tendency env of a run: scenario env + TendencyAgent (planner built once) + features + reward."""
    from tendency.agents import TendencyAgent
    from tendency.learning.env import TendencyEnv
    from tendency.scenarios import make_scenario

    driving = make_scenario(spec.scenario, spec.variant, config=spec.scenario_config)
    agent = TendencyAgent(0.0, spec.planner_config, n_lanes=spec.scenario_config.n_lanes)
    return TendencyEnv(driving, agent, features=spec.learning.features, reward=spec.learning.reward,
                       seed_schedule=seed_schedule, record=record)


def make_sac(vec_env, learning: LearningConfig, seed: int):
    from stable_baselines3 import SAC

    s, t = learning.sac, learning.training
    return SAC(
        "MlpPolicy", vec_env, learning_rate=s.learning_rate, buffer_size=s.buffer_size,
        learning_starts=s.learning_starts, batch_size=s.batch_size, tau=s.tau, gamma=s.gamma,
        train_freq=s.train_freq, gradient_steps=s.gradient_steps, ent_coef=sb3_ent_coef(s.ent_coef),
        target_entropy="auto" if s.target_entropy is None else s.target_entropy,
        policy_kwargs=dict(net_arch=dict(pi=list(s.actor_layers), qf=list(s.critic_layers)), n_critics=2),
        stats_window_size=t.moving_average_episodes, seed=seed, device="cpu", verbose=0,
    )


def configure_torch(learning: LearningConfig) -> None:
    import torch

    torch.set_num_threads(learning.training.torch_threads)
    if learning.training.deterministic:
        torch.use_deterministic_algorithms(True)


def checkpoint_meta(spec: RunSpec, seed: int, step: int, feature_names: tuple[str, ...]) -> dict[str, Any]:
    return {
        "scenario": spec.scenario,
        "variant": spec.variant,
        "seed": seed,
        "step": step,
        "total_steps": spec.total_steps,
        "n_lanes": spec.scenario_config.n_lanes,
        "feature_names": list(feature_names),
        "features": to_dict(spec.learning.features),
        "learning": to_dict(spec.learning),
        "scenario_config": spec.scenario_config.to_dict(),
        "planner_config": to_dict(spec.planner_config),
        "versions": _versions(),
    }


def rng_state(model) -> dict[str, Any]:
    import torch

    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
            "action_space": model.action_space.np_random.bit_generator.state}


def restore_rng(model, state: dict[str, Any]) -> None:
    import torch

    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    model.action_space.np_random.bit_generator.state = state["action_space"]


def _make_logger(seed_dir: pathlib.Path, resume_step: int | None):
    from stable_baselines3.common.logger import CSVOutputFormat, Logger, TensorBoardOutputFormat
    from torch.utils.tensorboard import SummaryWriter

    class ResumableCSV(CSVOutputFormat):
        """SB3's CSV writer that, on resume, keeps the rows up to the checkpoint's step and appends."""

        def __init__(self, filename: pathlib.Path, keep_until: int | None) -> None:
            header: list[str] = []
            rows: list[list[str]] = []
            if keep_until is not None and filename.exists():
                with filename.open(newline="") as fh:
                    reader = csv.reader(fh)
                    header = next(reader, [])
                    col = header.index("time/total_timesteps") if "time/total_timesteps" in header else None
                    for row in reader:
                        if col is not None and row[col] and float(row[col]) <= keep_until:
                            rows.append(row)
            super().__init__(str(filename))
            if header:
                self.keys = list(header)
                writer = csv.writer(self.file, lineterminator="\n")
                writer.writerow(header)
                writer.writerows(rows)
                self.file.flush()

    class ResumableTensorBoard(TensorBoardOutputFormat):
        """SB3's TensorBoard writer; on resume, TensorBoard discards events logged after the checkpoint."""

        def __init__(self, folder: pathlib.Path, purge_step: int | None) -> None:  # noqa: D107 - SB3's, plus purge
            self.writer = SummaryWriter(log_dir=str(folder),
                                        purge_step=None if purge_step is None else purge_step + 1)
            self._is_closed = False

    (seed_dir / "tb").mkdir(parents=True, exist_ok=True)
    formats = [ResumableCSV(seed_dir / "progress.csv", resume_step),
               ResumableTensorBoard(seed_dir / "tb", resume_step)]
    return Logger(folder=str(seed_dir), output_formats=formats)


# ----------------------------------------------------------------------------------------------------
# Signals
# ----------------------------------------------------------------------------------------------------
class Interrupted(Exception):
    """Raised inside ``learn`` at a step boundary after the checkpoint was written."""

    def __init__(self, step: int):
        super().__init__(f"interrupted at step {step}")
        self.step = step


_STOP = {"requested": False}


def request_stop(*_args) -> None:
    """Signal handler: finish the current step, checkpoint, stop. A second signal interrupts at once."""
    if _STOP["requested"]:
        raise KeyboardInterrupt
    _STOP["requested"] = True


class _Signals:
    """Install ``request_stop`` for SIGINT and SIGTERM while training (main thread only; nests)."""

    depth = 0

    def __enter__(self):
        if _Signals.depth == 0:
            _STOP["requested"] = False
        _Signals.depth += 1
        self._old = {}
        if _is_main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, request_stop)
        return self

    def __exit__(self, *exc):
        _Signals.depth -= 1
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def _is_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


# ----------------------------------------------------------------------------------------------------
# The training callback: bookkeeping, logging, progress bar, checkpoints
# ----------------------------------------------------------------------------------------------------
def _fresh_progress() -> dict[str, Any]:
    return {"step": 0, "wall_time_s": 0.0, "episodes": [], "collisions": 0, "fallbacks": 0,
            "emergency_steps": 0, "min_gap_m": None, "solve_ms": [], "last_logged": 0, "last_saved": 0}


def _make_callback(*, spec: RunSpec, seed: int, seed_dir: pathlib.Path, env, progress: dict[str, Any],
                   show_progress: bool, position: int, stop_after: int | None):
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    t_cfg = spec.learning.training

    class TrainingCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__(verbose=0)
            self.p = progress
            self._interval_reset()
            self.bar = None
            self._session_start = time.perf_counter()
            self._wall_at_start = progress["wall_time_s"]

        # -- helpers
        def _interval_reset(self) -> None:
            self.i_ms: list[float] = []
            self.i_gap = math.inf
            self.i_terms = np.zeros(3)
            self.i_speed = 0.0
            self.i_tend_err = 0.0
            self.i_fallbacks = 0
            self.i_steps = 0
            self.i_t0 = time.perf_counter()

        def wall(self) -> float:
            return self._wall_at_start + time.perf_counter() - self._session_start

        def _on_training_start(self) -> None:
            self.bar = tqdm(total=spec.total_steps, initial=self.num_timesteps, desc=f"seed {seed}", unit="step",
                            file=sys.stderr, disable=not show_progress, position=position, leave=True,
                            dynamic_ncols=True, mininterval=0.5)

        def _on_step(self) -> bool:
            info = self.locals["infos"][0]
            p = self.p
            ms = float(info["planner_solve_ms"])
            p["solve_ms"].append(round(ms, 3))
            p["fallbacks"] += int(info["fallback"])
            p["emergency_steps"] += int(info["emergency"])
            gap = float(info.get("min_gap_m", math.inf))
            p["min_gap_m"] = gap if p["min_gap_m"] is None else min(p["min_gap_m"], gap)
            self.i_ms.append(ms)
            self.i_gap = min(self.i_gap, gap)
            self.i_terms += (info["reward_speed"], info["reward_proximity"], info["reward_tendency"])
            self.i_speed += float(info["ego_speed"])
            self.i_tend_err += abs(float(info["tendency"]) - float(info["target_tendency"]))
            self.i_fallbacks += int(info["fallback"])
            self.i_steps += 1
            summary = info.get("episode_summary")
            if summary is not None:
                p["collisions"] += int(summary["collided"])
                p["episodes"].append({"episode": len(p["episodes"]), "end_step": int(self.num_timesteps),
                                      **{k: _json_number(v) for k, v in summary.items()}})
            if self.bar is not None:
                self.bar.update(1)
                if self.num_timesteps % 10 == 0 or summary is not None:
                    last = p["episodes"][-1]["return"] if p["episodes"] else float("nan")
                    recent = p["solve_ms"][-100:]
                    self.bar.set_postfix_str(f"ret {last:.1f} | coll {p['collisions']} | fb {p['fallbacks']} | "
                                             f"ms {np.mean(recent):.1f}", refresh=False)
            return True

        def _on_rollout_start(self) -> None:
            step = self.model.num_timesteps
            p = self.p
            if step > p["last_logged"] and step % t_cfg.log_every == 0:
                self.log_now()
            if step > p["last_saved"] and step % t_cfg.checkpoint_every == 0:
                self.save()
            if _STOP["requested"] or (stop_after is not None and step >= stop_after):
                if step > p["last_saved"]:
                    self.save()
                raise Interrupted(step)

        # -- logging and checkpoints
        def log_now(self) -> None:
            p, lg, n = self.p, self.logger, max(self.i_steps, 1)
            elapsed = max(time.perf_counter() - self.i_t0, 1e-9)
            lg.record("rollout/reward_speed", self.i_terms[0] / n)
            lg.record("rollout/reward_proximity", self.i_terms[1] / n)
            lg.record("rollout/reward_tendency", self.i_terms[2] / n)
            lg.record("rollout/speed_mps", self.i_speed / n)
            lg.record("rollout/tendency_error", self.i_tend_err / n)
            if p["episodes"]:
                lg.record("rollout/ep_return_last", p["episodes"][-1]["return"])
            lg.record("safety/collisions", p["collisions"])
            lg.record("safety/fallbacks", p["fallbacks"])
            lg.record("safety/emergency_steps", p["emergency_steps"])
            lg.record("safety/fallback_rate", self.i_fallbacks / n)
            if math.isfinite(self.i_gap):
                lg.record("safety/min_gap_m", self.i_gap)
            if self.i_ms:
                lg.record("time/planner_ms", float(np.mean(self.i_ms)))
                lg.record("time/planner_p95_ms", float(np.percentile(self.i_ms, 95)))
            lg.record("time/steps_per_s", self.i_steps / elapsed)
            lg.record("time/wall_time_s", self.wall())
            self.model.dump_logs()
            p["last_logged"] = int(self.model.num_timesteps)
            self._interval_reset()

        def save(self) -> None:
            p = self.p
            p["step"] = p["last_saved"] = int(self.model.num_timesteps)
            p["wall_time_s"] = self.wall()
            model = self.model
            ckpt.write_checkpoint(
                seed_dir / ckpt.FILENAME,
                meta=checkpoint_meta(spec, seed, p["step"], env.feature_names),
                model=ckpt.to_bytes(model.save), replay_buffer=ckpt.to_bytes(model.save_replay_buffer),
                env_state=env.get_state(), rng=rng_state(model), progress=p)
            _write_episodes_csv(seed_dir, p["episodes"])

        def _on_training_end(self) -> None:
            self.close_bar()

        def close_bar(self) -> None:
            if self.bar is not None:
                self.bar.close()
                self.bar = None

    return TrainingCallback()


def _json_number(v: Any) -> Any:
    if isinstance(v, (bool, str)) or v is None:
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    v = float(v)
    return v if math.isfinite(v) else None


def _write_episodes_csv(seed_dir: pathlib.Path, episodes: list[dict[str, Any]]) -> None:
    if not episodes:
        return
    tmp = seed_dir / "episodes.csv.tmp"
    keys = list(episodes[0])
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(episodes)
    os.replace(tmp, seed_dir / "episodes.csv")


# ----------------------------------------------------------------------------------------------------
# One seed
# ----------------------------------------------------------------------------------------------------
def train_seed(spec: RunSpec, seed: int, seed_dir: pathlib.Path, *, show_progress: bool = True, position: int = 0,
               stop_after: int | None = None) -> dict[str, Any] | None:
    """Train (or resume) one seed to ``spec.total_steps``. Returns its summary, or None if it was interrupted
    (a checkpoint is on disk). ``stop_after`` simulates a signal at that step (tests)."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv

    configure_torch(spec.learning)
    seed_dir.mkdir(parents=True, exist_ok=True)
    env = build_env(spec)
    vec = DummyVecEnv([lambda: env])
    path = seed_dir / ckpt.FILENAME
    if path.exists():
        state = ckpt.read_checkpoint(path)
        ckpt.check_compatible(state.meta, scenario=spec.scenario, feature_names=env.feature_names, path=path)
        if state.meta.get("seed") != seed:
            raise ConfigError(f"checkpoint '{path}' belongs to seed {state.meta.get('seed')}, not {seed}")
        model = SAC.load(io.BytesIO(state.model), env=vec, device="cpu", force_reset=False)
        model.load_replay_buffer(io.BytesIO(state.replay_buffer))
        env.set_state(state.env_state)
        restore_rng(model, state.rng)
        vec._reset_seeds()  # SAC.load re-seeded the vec env; the restored env continues its own schedule
        progress = state.progress
        fresh = False
    else:
        model = make_sac(vec, spec.learning, seed)
        progress = _fresh_progress()
        fresh = True
    if progress["step"] >= spec.total_steps and (seed_dir / SUMMARY).exists():
        return json.loads((seed_dir / SUMMARY).read_text())
    model.set_logger(_make_logger(seed_dir, None if fresh else progress["step"]))
    callback = _make_callback(spec=spec, seed=seed, seed_dir=seed_dir, env=env, progress=progress,
                              show_progress=show_progress, position=position, stop_after=stop_after)
    remaining = spec.total_steps - model.num_timesteps
    try:
        with _Signals():
            if remaining > 0:
                model.learn(total_timesteps=remaining, callback=callback, log_interval=None,
                            reset_num_timesteps=fresh, progress_bar=False)
    except Interrupted as exc:
        callback.close_bar()
        log.info("seed %d interrupted at step %d; checkpoint in %s", seed, exc.step, path)
        model.logger.close()
        return None
    except BaseException:
        callback.close_bar()
        raise
    if model.num_timesteps > progress["last_logged"]:
        callback.log_now()
    if model.num_timesteps > progress["last_saved"]:
        callback.save()
    model.logger.close()
    summary = training_summary(spec, seed, progress)
    _write_json_atomic(seed_dir / SUMMARY, summary)
    return summary


def training_summary(spec: RunSpec, seed: int, progress: dict[str, Any]) -> dict[str, Any]:
    t = spec.learning.training
    eps = progress["episodes"]
    end_steps = np.array([e["end_step"] for e in eps], dtype=float)
    returns = np.array([e["return"] for e in eps], dtype=float)
    plateau, converge = plateau_and_convergence(end_steps, returns, total_steps=spec.total_steps,
                                                window=t.moving_average_episodes,
                                                plateau_fraction=t.plateau_fraction, tolerance=t.converge_tolerance)
    ma = moving_average(returns, t.moving_average_episodes) if len(eps) else np.zeros(0)
    solve = np.asarray(progress["solve_ms"], dtype=float)
    steps = int(progress["step"])
    return {
        "scenario": spec.scenario,
        "variant": spec.variant,
        "seed": seed,
        "steps": steps,
        "wall_time_s": round(progress["wall_time_s"], 2),
        "steps_per_s": round(steps / progress["wall_time_s"], 2) if progress["wall_time_s"] > 0 else None,
        "episodes": len(eps),
        "collisions": int(progress["collisions"]),
        "fallbacks": int(progress["fallbacks"]),
        "emergency_steps": int(progress["emergency_steps"]),
        "min_gap_m": progress["min_gap_m"],
        "planner_ms": {"mean": _r(solve.mean()) if solve.size else None,
                       "median": _r(np.median(solve)) if solve.size else None,
                       "p95": _r(np.percentile(solve, 95)) if solve.size else None,
                       "max": _r(solve.max()) if solve.size else None},
        "steps_to_converge": converge,
        "plateau_return": _r(plateau) if plateau is not None else None,
        "convergence": {"moving_average_episodes": t.moving_average_episodes,
                        "plateau_fraction": t.plateau_fraction, "tolerance": t.converge_tolerance,
                        "definition": "first episode end step after which the moving-average return stays within "
                                      "tolerance * |plateau| of the plateau = mean moving average over the episodes "
                                      "ending in the last plateau_fraction of the steps"},
        "return_curve": [{"episode": e["episode"], "step": e["end_step"], "return": _r(e["return"]),
                          "moving_average": _r(m), "length": e["steps"]} for e, m in zip(eps, ma)],
    }


def _r(x: float) -> float:
    return round(float(x), 4)


def _write_json_atomic(path: pathlib.Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


# ----------------------------------------------------------------------------------------------------
# A run of several seeds
# ----------------------------------------------------------------------------------------------------
def start_run(out: pathlib.Path, spec: RunSpec) -> None:
    """Create the run directory and its resolved ``config.yaml`` (the caller checked ``out`` is new)."""
    out.mkdir(parents=True, exist_ok=True)
    write_yaml(out / "config.yaml", spec.to_yaml_dict())


def load_run(out: pathlib.Path) -> RunSpec:
    """The spec of an existing run directory (for ``--resume``)."""
    from tendency.config import read_yaml

    cfg_path = out / "config.yaml"
    if not out.is_dir():
        raise ConfigError(f"--resume: '{out}' is not a directory")
    if not cfg_path.is_file():
        raise ConfigError(f"--resume: '{out}' has no config.yaml; not a training run directory")
    data = read_yaml(cfg_path, what="--resume")
    if data.get("command") != "train":
        raise ConfigError(f"--resume: '{cfg_path}' is not a training run's config")
    return RunSpec.from_yaml_dict(data, str(cfg_path))


def validate_resume(out: pathlib.Path, spec: RunSpec) -> None:
    """Before resuming anything: every existing checkpoint must be readable and match the run."""
    for seed in spec.seeds:
        path = out / f"seed_{seed}" / ckpt.FILENAME
        if path.exists():
            meta = ckpt.read_meta(path)
            from tendency.learning.features import feature_names

            names = feature_names(spec.scenario_config.n_lanes, spec.learning.features)
            ckpt.check_compatible(meta, scenario=spec.scenario, feature_names=names, path=path)


def run_seeds(out: pathlib.Path, spec: RunSpec, *, jobs: int = 1, show_progress: bool = True) -> dict[str, Any]:
    """Train every seed of ``spec`` under ``out`` (sequentially, or ``jobs`` processes), then write the
    learning curve. Returns ``{"summaries": {seed: summary}, "interrupted": [seeds]}``."""
    summaries: dict[int, dict[str, Any]] = {}
    interrupted: list[int] = []
    if jobs <= 1 or len(spec.seeds) == 1:
        with _Signals():
            for seed in spec.seeds:
                if _STOP["requested"]:
                    interrupted.append(seed)
                    continue
                result = train_seed(spec, seed, out / f"seed_{seed}", show_progress=show_progress)
                if result is None:
                    interrupted.append(seed)
                else:
                    summaries[seed] = result
    else:
        summaries, interrupted = _run_parallel(out, spec, jobs, show_progress)
    if not interrupted:
        write_run_curve(out, spec, summaries)
    return {"summaries": summaries, "interrupted": interrupted}


def _seed_worker(args) -> tuple[int, dict[str, Any] | None]:
    out, spec, seed, position, show_progress = args
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    return seed, train_seed(spec, seed, out / f"seed_{seed}", show_progress=show_progress, position=position)


def _run_parallel(out, spec, jobs, show_progress):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    summaries, interrupted = {}, []
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        def forward(signum, _frame):
            _STOP["requested"] = True
            for proc in list(getattr(pool, "_processes", {}).values()):
                try:
                    os.kill(proc.pid, signum)
                except OSError:
                    pass

        old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            futures = [pool.submit(_seed_worker, (out, spec, seed, k % jobs, show_progress))
                       for k, seed in enumerate(spec.seeds)]
            for fut in futures:
                seed, result = fut.result()
                if result is None:
                    interrupted.append(seed)
                else:
                    summaries[seed] = result
        finally:
            for s, h in old.items():
                signal.signal(s, h)
    return summaries, interrupted


def write_run_curve(out: pathlib.Path, spec: RunSpec, summaries: dict[int, dict[str, Any]]) -> pathlib.Path | None:
    curves = {}
    for seed, s in summaries.items():
        pts = s["return_curve"]
        if pts:
            curves[seed] = (np.array([p["step"] for p in pts]), np.array([p["moving_average"] for p in pts]))
    if not curves:
        return None
    title = f"{spec.scenario}: average return in {len(curves)} run{'s' if len(curves) != 1 else ''}"
    return write_learning_curve(out, curves, total_steps=spec.total_steps,
                                every=spec.learning.training.log_every, title=title)


def with_steps(spec: RunSpec, steps: int) -> RunSpec:
    """``spec`` with another step budget (tests)."""
    training = dataclasses.replace(spec.learning.training, total_steps=steps)
    return dataclasses.replace(spec, learning=dataclasses.replace(spec.learning, training=training))

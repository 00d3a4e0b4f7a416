"""Settings of the tendency learner: features, reward, SAC and the training loop, with units.

A training config file is YAML with optional sections ``features``, ``reward``, ``sac``, ``training``
(this module) and ``planner``, ``scenario`` (the planner's and the scenario's own settings). Every key is
a field below; an unknown key or an out-of-range value is a one-line :class:`~tendency.errors.ConfigError`
naming the dotted key.
"""
from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass, field
from typing import Any

from tendency.config import from_dict
from tendency.e2e.config import E2EConfig
from tendency.resolve import SCENARIO_PLANNER_SECTIONS, read_config_sections
from tendency.validation import Bound, check_fields, count, fail, finite, non_negative, positive, register

LEARNING_SECTIONS = ("features", "reward", "sac", "training", "e2e")
OTHER_SECTIONS = SCENARIO_PLANNER_SECTIONS
TRAINING_SECTIONS = LEARNING_SECTIONS + OTHER_SECTIONS  # what a training config file may hold
OPEN_LANE_RULES = ("progress", "gap", "hindsight")


@dataclass(frozen=True)
class FeatureConfig:
    """What the tendency network sees (DESIGN.md: ``s^eps = [D_1, L_1, ..., D_m, L_m]`` plus optional extras)."""

    max_distance_m: float = 100.0  # D_max [m]: a front gap of D_max or more reads D = 1
    ego_speed: bool = True  # append v_ego / v_max (the "progress" rule of r_dt depends on it)
    relative_speeds: bool = True  # append, per lane, (v_front - v_ego) / v_max clipped to [-1, 1]
    interaction_progress: bool = True  # append, per lane, the interaction model's look-ahead progress vs own lane
    progress_lookahead_s: float = 8.0  # [s] IDM roll-out of those entries (the same as reward.lookahead_s)
    progress_scale_m: float = 40.0  # [m] a progress difference of this much reads +-1
    # what the interaction model's rule does not look at (all off by default: the shipped models' state):
    progress_horizons_s: tuple[float, ...] = ()  # [s] further roll-outs of the progress entries, one block each
    rear: bool = False  # append, per lane, the gap behind (R_j) and the follower's relative speed (W_j)
    lane_flow: bool = False  # append, per lane, the mean speed of the lane's traffic ahead vs the ego (F_j)
    residual: bool = False  # append the greedy rule's tendency; the network's output is added to it (features.py)


@dataclass(frozen=True)
class RewardConfig:
    """``r = r_s + r_n + r_dt`` (paper Eqs. 28-31, coefficients of its Table). See ``docs/reward.md``."""

    speed_weight: float = 1.3  # rho_s [-]
    proximity_weight: float = -0.08  # rho_n [m^2]
    proximity_min_distance_m: float = 1.0  # [m] centre distances below this count as this (no blow-up)
    tendency_weight: float = 20.0  # rho_dt [-]
    tendency_scale: float = 0.025  # [-] r_dt = rho_dt * scale * (1/2 - lane error / (m - 1)); see docs/reward.md
    # which lane is "the more wide-open direction" r_dt points at (docs/reward.md):
    open_lane_rule: str = "progress"  # "progress": the interaction model's look-ahead; "gap": the front gaps;
    # "hindsight": the lane that turned out most open, judged on the episode's recorded traffic (hindsight.py)
    lookahead_s: float = 8.0  # [s] "progress": IDM roll-out length per lane
    progress_margin_m: float = 2.0  # [m] "progress": a neighbour must promise this much more than the ego's lane
    lane_change_margin_m: float = 10.0  # [m] "gap": another lane is "freer" only if its gap is this much larger
    enter_gap_m: float = 5.0  # [m] "gap": a lane whose front gap is below this cannot be entered (nor crossed)
    hindsight_s: float = 10.0  # [s] "hindsight": how long each lane's ghost follows the recorded traffic
    hindsight_min_s: float = 3.0  # [s] "hindsight": steps with less of the episode after them get no r_dt


@dataclass(frozen=True)
class SacSettings:
    """Soft Actor-Critic (stable-baselines3). Defaults: the paper's Table and DESIGN.md."""

    learning_rate: float = 1e-3  # [-] Adam, actor, critics and temperature (SB3 default 3e-4 learns slower here; docs/learning.md)
    buffer_size: int = 100_000  # [transitions]
    learning_starts: int = 500  # [steps] uniform-random tendencies before the first update
    batch_size: int = 256  # n_b
    tau: float = 0.005  # [-] Polyak factor of the target critics
    gamma: float = 0.99  # discount
    train_freq: int = 1  # [steps] between updates
    gradient_steps: int = 1  # updates per train_freq
    actor_layers: tuple[int, ...] = (256, 256)  # hidden widths of the tendency network
    critic_layers: tuple[int, ...] = (256,)  # hidden widths of each of the twin Q networks
    ent_coef: str | float = "auto"  # "auto" (learned temperature, init 1), "auto_<init>", or a fixed number
    target_entropy: float | None = None  # None = SB3's "auto" = -dim(action) = -1


@dataclass(frozen=True)
class TrainingSettings:
    """The training loop."""

    total_steps: int = 10_000  # [steps] per seed (the paper's T_total)
    episode_duration_s: float = 30.0  # [s] training episodes (evaluation uses the scenario's own length)
    checkpoint_every: int = 1_000  # [steps]
    log_every: int = 100  # [steps] between rows of progress.csv / TensorBoard points
    torch_threads: int = 1  # [-] torch.set_num_threads in the training process
    deterministic: bool = True  # torch deterministic algorithms (needed for bit-exact resume)
    moving_average_episodes: int = 10  # [episodes] window of the moving-average return (its noise < the 5 % band)
    plateau_fraction: float = 0.2  # [-] the plateau is the mean moving average over this last part of the steps
    converge_tolerance: float = 0.05  # [-] "converged" = moving average within this fraction of the plateau


@dataclass(frozen=True)
class LearningConfig:
    features: FeatureConfig = field(default_factory=FeatureConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    sac: SacSettings = field(default_factory=SacSettings)
    training: TrainingSettings = field(default_factory=TrainingSettings)
    e2e: E2EConfig = field(default_factory=E2EConfig)  # the end-to-end baseline's own settings (--agent sac-e2e)


def learning_config_from(data: dict[str, Any] | None) -> LearningConfig:
    """Build and validate a :class:`LearningConfig` from a mapping of the learning sections."""
    cfg = from_dict(LearningConfig, data or {})
    validate(cfg)
    return cfg


def read_training_file(path: str | pathlib.Path) -> dict[str, Any]:
    """Read a training config file; refuse unknown sections (one line naming the section)."""
    return read_config_sections(path, TRAINING_SECTIONS)


def _check(ok: bool, key: str, value: Any, why: str) -> None:
    if not ok:
        raise fail(key, value, why)


def validate(cfg: LearningConfig) -> None:
    """Range checks (the tables below, then the rules between fields); the first violation raises a
    ConfigError naming the dotted key."""
    for section in ("features", "reward", "sac", "training"):
        check_fields(getattr(cfg, section), section)
    r, s = cfg.reward, cfg.sac
    _check(r.open_lane_rule in OPEN_LANE_RULES, "reward.open_lane_rule", r.open_lane_rule,
           f"allowed: {', '.join(OPEN_LANE_RULES)}")
    _check(r.hindsight_min_s <= r.hindsight_s, "reward.hindsight_min_s", r.hindsight_min_s,
           f"must not exceed reward.hindsight_s ({r.hindsight_s})")
    _check(_valid_ent_coef(s.ent_coef), "sac.ent_coef", s.ent_coef, "must be 'auto', 'auto_<init>' or a number > 0")
    _check(not cfg.features.residual or cfg.features.interaction_progress, "features.residual", True,
           "needs features.interaction_progress: true (the rule's tendency is read from the progress roll-out)")
    horizons = cfg.features.progress_horizons_s
    _check(len(set(horizons)) == len(horizons), "features.progress_horizons_s", list(horizons),
           "each horizon at most once")
    _check(s.batch_size <= s.buffer_size, "sac.batch_size", s.batch_size, "must not exceed sac.buffer_size")


# Bounds of every numeric setting (tendency.validation). SB3's replay buffer allocates buffer_size
# transitions up front (observation, next observation, action, reward, done: ~200 bytes each with the
# default features), so its bound keeps that allocation at a few GB.
MAX_BUFFER_SIZE = 10_000_000
register(FeatureConfig, {
    "max_distance_m": positive("m"),
    "progress_lookahead_s": Bound(gt=0, le=60, unit="s"),
    "progress_scale_m": positive("m"),
    "progress_horizons_s": Bound(gt=0, le=60, unit="s", items=True, allow_empty=True),
})
register(RewardConfig, {
    "speed_weight": finite(),
    "proximity_weight": finite("m^2"),
    "proximity_min_distance_m": positive("m"),
    "tendency_weight": finite(),
    "tendency_scale": non_negative(),
    "lookahead_s": Bound(gt=0, le=60, unit="s"),
    "progress_margin_m": non_negative("m"),
    "lane_change_margin_m": non_negative("m"),
    "enter_gap_m": non_negative("m"),
    "hindsight_s": Bound(gt=0, le=60, unit="s"),
    "hindsight_min_s": Bound(ge=0, le=60, unit="s"),
})
register(SacSettings, {
    "learning_rate": Bound(gt=0, le=1),
    "buffer_size": count(1, MAX_BUFFER_SIZE, "transitions"),
    "learning_starts": count(0, 10**9, "steps"),
    "batch_size": count(1, 100_000),
    "tau": Bound(gt=0, le=1),
    "gamma": Bound(ge=0, lt=1),
    "train_freq": count(1, 10**6, "steps"),
    "gradient_steps": count(1, 10_000),
    "actor_layers": Bound(ge=1, le=4096, integer=True, items=True),
    "critic_layers": Bound(ge=1, le=4096, integer=True, items=True),
    "target_entropy": finite(optional=True, null_means="-dim(action)"),
})
register(TrainingSettings, {
    "total_steps": count(1, 10**9, "steps"),
    "episode_duration_s": Bound(gt=0, le=3600, unit="s"),
    "checkpoint_every": count(1, 10**9, "steps"),
    "log_every": count(1, 10**9, "steps"),
    "torch_threads": count(1, 1024),
    "moving_average_episodes": count(1, 10**6, "episodes"),
    "plateau_fraction": Bound(gt=0, le=1),
    "converge_tolerance": Bound(gt=0, lt=1),
})


def _valid_ent_coef(value: str | float) -> bool:
    if value == "auto":
        return True
    if isinstance(value, str) and value.startswith("auto_"):
        value = value[len("auto_"):]
    try:
        v = float(value)
    except ValueError:
        return False
    return math.isfinite(v) and v > 0


def sb3_ent_coef(value: str | float) -> str | float:
    """The ``ent_coef`` argument of SB3's SAC for our setting."""
    return value if isinstance(value, str) and value.startswith("auto") else float(value)

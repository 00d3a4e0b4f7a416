"""``tendency stress``: every family's episodes for one agent, serially or as Ray tasks, and their summary.

One episode is one task (:func:`run_stress_episode`), a pure function of its :class:`EpisodeTask`: the family,
the episode's index and the run seed fix every random number (the family's draw, the traffic, the perception
noise, the injected faults), so a serial run and a Ray run give the same records in the same order. A worker
builds each agent once (the planner's NLP, the policy) and resets it before every episode.

Safety accounting per episode: any contact (``collided``), the contacts the ego is to blame for
(``at_fault``: :meth:`~tendency.scenarios.env.DrivingEnv.at_fault`), road departure, the smallest exact
bumper gap, the steps of each fallback rung, the slowest planner step, and the unhandled failures: an exception
that escaped the agent, a non-finite control, or an injected fault that the step's plan does not answer with a
failed attempt. Only collided episodes keep their step logs (``episodes/FAMILY_K.npz``), for investigation.
"""
from __future__ import annotations

import logging
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from tendency.errors import ConfigError
from tendency.evaluation.agents import AgentFlags, evaluation_agent
from tendency.episodes import EpisodeLog, end_reason
from tendency.names import END_TO_END, STRESSED_AGENTS
from tendency.planning.results import Rung
from tendency.realtime import collector_off
from tendency.stress.faults import FaultLog, inject_solver_faults, remove_solver_faults
from tendency.stress.families import BASE_SCENARIO, DEFAULT_FAULT_RATE, FAMILIES, STRESS_DURATION_S, Family
from tendency.stress.perception import Perception
from tendency.scenarios import SCENARIOS
from tendency.scenarios.env import DrivingEnv

log = logging.getLogger(__name__)

FALLBACK_RUNGS = tuple(r for r in Rung if r != Rung.NOMINAL)


@dataclass(frozen=True)
class AgentChoice:
    """Which agent drives, as the worker rebuilds it: ``tendency`` (``checkpoint`` or the shipped model),
    ``mpc`` or ``sac-e2e``; ``planner`` holds settings over the planner's (e.g. the lateral prediction)."""

    agent: str
    checkpoint: str | None = None
    planner: tuple[tuple[str, Any], ...] = ()

    def flags(self, n_lanes: int) -> AgentFlags:
        """The evaluation flags of this agent on a road of ``n_lanes`` lanes: the learned tendency drives every
        lane count, through a lane window where it differs from the network's (agents/lane_window.py)."""
        import pathlib

        return AgentFlags(agent=self.agent, checkpoint=pathlib.Path(self.checkpoint) if self.checkpoint else None)


@dataclass(frozen=True)
class EpisodeTask:
    """One stress episode to run (a Ray task's argument: small and picklable)."""

    agent: AgentChoice
    family: str
    index: int  # the episode's number within its family
    seed: int  # the run seed
    duration_s: float = STRESS_DURATION_S
    fault_rate: float = DEFAULT_FAULT_RATE


def episode_streams(seed: int, family: str, index: int) -> tuple[np.random.Generator, int, np.random.Generator,
                                                                  np.random.Generator]:
    """(the family's draw, the traffic seed, perception noise, solver faults) of one episode: derived from the
    run seed, the family's name (not its position, so ``--families`` picks the same episodes) and the index."""
    root = np.random.SeedSequence([seed, zlib.crc32(family.encode()), index])
    draw, noise, faults = (np.random.default_rng(s) for s in root.spawn(3))
    return draw, int(root.generate_state(1, dtype=np.uint32)[0]), noise, faults


def unsupported(agent: str, family: Family) -> str | None:
    """Why ``agent`` does not drive ``family`` (None: it does)."""
    if agent == END_TO_END and family.name == "lanes":
        return "the end-to-end policy's observation is fixed to the 3-lane road it was trained on"
    if agent == END_TO_END and family.name == "faults":
        return "the end-to-end baseline has no solver to inject faults into"
    return None


def driver_label(choice: AgentChoice, n_lanes: int, agent=None) -> str:
    """What drove the episodes: the agent (and its checkpoint); with ``agent`` (the built one) it also says when
    the learned tendency read the road through a lane window of another lane count."""
    label = choice.agent if choice.checkpoint is None else f"{choice.agent} ({choice.checkpoint})"
    window = getattr(getattr(agent, "tendency_source", None), "window", None)
    if window is not None and window != n_lanes:
        label += f": learned tendency through a {window}-lane window on {n_lanes} lanes"
    return label


# ------------------------------------------------------------------------------------------------ the task
_AGENTS: dict[tuple[AgentChoice, int], Any] = {}  # per worker process: agents built once, reset per episode


def build_agent(choice: AgentChoice, n_lanes: int, duration_s: float = STRESS_DURATION_S):
    """The :class:`~tendency.evaluation.agents.EvaluationAgent` of ``choice`` on a road of ``n_lanes`` lanes."""
    name, variant = BASE_SCENARIO
    sections = {"scenario": {"n_lanes": n_lanes}, "planner": dict(choice.planner)}
    return evaluation_agent(choice.flags(n_lanes), scenario=name, variant=variant, duration_s=duration_s,
                            sections=sections)


def _cached_agent(choice: AgentChoice, n_lanes: int):
    key = (choice, n_lanes)
    if key not in _AGENTS:
        _AGENTS[key] = build_agent(choice, n_lanes).agent
    return _AGENTS[key]


def episode_config(task: EpisodeTask, parameters: dict[str, Any] | None = None):
    """(the episode's ScenarioConfig, its EpisodeSetup, and the streams it drives with); ``parameters``: the
    family's explicit parameters instead of its random draw (the traffic, noise and fault streams are the same)."""
    draw, traffic_seed, noise, faults = episode_streams(task.seed, task.family, task.index)
    family = FAMILIES[task.family]
    setup = (family.sample(draw, task.duration_s, task.fault_rate) if parameters is None
             else family.setup(parameters, task.duration_s, task.fault_rate))
    name, variant = BASE_SCENARIO
    config = SCENARIOS[name].config(variant, duration_s=task.duration_s, **dict(setup.scenario))
    return config, setup, traffic_seed, noise, faults


def run_stress_episode(task: EpisodeTask) -> dict[str, Any]:
    """Drive one stress episode; returns its record (and, if it collided, its step log under ``"log"``)."""
    config, setup, traffic_seed, noise_rng, fault_rng = episode_config(task)
    agent = _cached_agent(task.agent, config.n_lanes)
    return drive_episode(task, config, setup, agent, traffic_seed, noise_rng, fault_rng)


def drive_episode(task: EpisodeTask, config, setup, agent, traffic_seed: int, noise_rng: np.random.Generator,
                  fault_rng: np.random.Generator, keep_log: bool = False) -> dict[str, Any]:
    """Drive one episode of ``config`` and ``setup`` with ``agent``; ``keep_log``: return the step log under
    ``"log"`` whatever happened (otherwise only for collided or unhandled episodes)."""
    env = DrivingEnv(config)
    env.reset(seed=traffic_seed)
    agent.reset()
    planner = getattr(agent, "planner", None)
    faults = FaultLog()
    if setup.fault_rate > 0 and planner is not None:
        inject_solver_faults(planner, fault_rng, setup.fault_rate, faults)
    try:
        with collector_off():  # no garbage-collector pause inside the control loop (tendency.realtime)
            record = _drive(env, agent, setup, noise_rng, faults, traffic_seed, keep_log)
    finally:
        if planner is not None:
            remove_solver_faults(planner)
    sizes = env.scene.traffic_sizes(config.vehicle.length, config.vehicle.width)
    if config.cut_in_time_s is not None:  # what the scripted cut-in realised (None: it never got in position)
        record["cut_in"] = env.unwrapped.cut_in_event()
    record.update(family=task.family, index=task.index, seed=traffic_seed, drawn=dict(setup.drawn),
                  vehicles=int(np.sum(~env.traffic_static)), long_vehicles=int(np.sum(sizes[:, 0] > config.vehicle.length)),
                  driver=driver_label(task.agent, config.n_lanes, agent))
    if keep_log:
        record["traffic_size"] = sizes  # [length, width] of every traffic vehicle, with the step log
    return record


def _drive(env, agent, setup, noise_rng: np.random.Generator, faults: FaultLog, traffic_seed: int,
           keep_log: bool = False) -> dict[str, Any]:
    cfg = env.config
    scene = env.scene
    perception = Perception(setup.perception, noise_rng, env.traffic_static, cfg.vehicle.length)
    delay = setup.perception.actuator_delay_steps
    # what the vehicle applies while the first delayed commands are on their way: hold the start speed
    pending_controls = [np.array([cfg.ego_initial_speed, 0.0], dtype=np.float32)] * delay
    pending_plant: list[tuple[float, float]] = [(0.0, 0.0)] * delay
    log_ = EpisodeLog(seed=traffic_seed, n_lanes=scene.lane_map.n_lanes, lane_width=scene.lane_map.lane_width)
    unhandled: list[str] = []
    info: dict[str, Any] = {}
    truncated = False
    step = 0
    while True:
        scene = env.scene
        faults.step = step
        try:
            decision = agent.act(perception.perceive(scene))
        except Exception as exc:  # noqa: BLE001 - an escaped exception is what the stress suite counts
            unhandled.append(f"step {step}: exception escaped the agent: {type(exc).__name__}: {exc}")
            break
        injected = faults.at_step(step)
        if injected > len(decision.plan.failures):
            unhandled.append(f"step {step}: {injected} injected faults, {len(decision.plan.failures)} answered")
        control = np.asarray(decision.control, dtype=np.float32)
        plant_input = getattr(decision, "plant_input", None)
        chosen = control if plant_input is None else np.asarray(plant_input, dtype=float)
        if not np.all(np.isfinite(chosen)):
            unhandled.append(f"step {step}: non-finite control {chosen.tolist()}")
            break
        if plant_input is None:
            pending_controls.append(control)
            applied = pending_controls.pop(0)
            _, _, terminated, truncated, info = env.step(applied)
        else:
            pending_plant.append(tuple(float(u) for u in plant_input))
            _, _, terminated, truncated, info = env.step_plant(*pending_plant.pop(0))
            applied = control
        log_.record(scene, decision, applied, info, keep_traffic=True)
        step += 1
        if terminated or truncated:
            break
    log_.finish(info, truncated)
    if unhandled:
        log_.end_reason = "unhandled_failure"
    rungs = np.asarray(log_.rung, dtype=int)
    speeds = np.array([e[3] for e in log_.ego]) if log_.ego else np.zeros(1)
    record = {
        "collided": bool(log_.collided),
        "at_fault_collision": bool(log_.at_fault),
        "at_fault_nuplan_collision": bool(log_.at_fault_nuplan),
        "off_road": bool(log_.off_road),
        "completed": bool(log_.completed and not unhandled),
        "end_reason": log_.end_reason or end_reason(info, truncated),
        "steps": log_.steps,
        "mean_speed_mps": float(np.mean(speeds)),
        "min_distance_m": float(np.min(log_.min_gap_m)) if log_.min_gap_m else float("nan"),
        "fallbacks": {r.name.lower(): int(np.sum(rungs == r)) for r in FALLBACK_RUNGS},
        "worst_step_ms": float(np.max(log_.solve_ms)) if log_.solve_ms else 0.0,
        "failed_attempts": int(log_.failures),
        "injected_faults": faults.counts(),
        "dropouts": perception.dropouts,
        "unhandled_failures": len(unhandled),
        "unhandled": unhandled,
    }
    if log_.collided or unhandled or keep_log:
        record["log"] = log_
    return record


# ------------------------------------------------------------------------------------------------ summary
BOUND_CONFIDENCE = 0.95  # of the rates' upper bounds (``*_rate_upper_95``)


def clopper_pearson_upper(k: int, n: int, confidence: float = BOUND_CONFIDENCE) -> float | None:
    """The exact one-sided Clopper-Pearson upper confidence bound of a rate seen ``k`` times in ``n`` trials:
    the rate ``p`` at which ``k`` or fewer events in ``n`` have probability ``1 - confidence``. That is the
    ``confidence`` quantile of Beta(k + 1, n - k); for ``k = 0`` it is ``1 - (1 - confidence)**(1/n)`` (0.000998
    for n = 3000 at 95 %: the "rule of three", 3/n, is its approximation); 1 for ``k = n``; None for no trials."""
    if n <= 0:
        return None
    if not 0 <= k <= n:
        raise ValueError(f"clopper_pearson_upper: need 0 <= k <= n, got k={k}, n={n}")
    if k == n:
        return 1.0
    if k == 0:
        return float(1.0 - (1.0 - confidence) ** (1.0 / n))
    from scipy.stats import beta

    return float(beta.ppf(confidence, k + 1, n - k))


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The stress.json entry of a set of episode records. ``at_fault_rate_upper_95`` and
    ``collision_rate_upper_95`` are the exact one-sided 95 % Clopper-Pearson upper bounds of the per-episode
    at-fault collision rate and collision rate (:func:`clopper_pearson_upper`; None without episodes)."""
    gaps = [r["min_distance_m"] for r in records if np.isfinite(r["min_distance_m"])]
    faults = {k: sum(r["injected_faults"][k] for r in records) for k in (records[0]["injected_faults"] if records else {})}
    collisions = sum(bool(r["collided"]) for r in records)
    at_fault = sum(bool(r["at_fault_collision"]) for r in records)
    at_fault_nuplan = sum(bool(r.get("at_fault_nuplan_collision", False)) for r in records)
    return {
        "episodes": len(records),
        "collisions": collisions,
        "at_fault_collisions": at_fault,
        "at_fault_rate_upper_95": clopper_pearson_upper(at_fault, len(records)),
        "at_fault_nuplan_collisions": at_fault_nuplan,
        "at_fault_nuplan_rate_upper_95": clopper_pearson_upper(at_fault_nuplan, len(records)),
        "collision_rate_upper_95": clopper_pearson_upper(collisions, len(records)),
        "off_road": sum(r["off_road"] for r in records),
        "completed": sum(r["completed"] for r in records),
        "min_distance_m": float(min(gaps)) if gaps else None,
        "mean_speed_mps": float(np.mean([r["mean_speed_mps"] for r in records])) if records else None,
        "steps": sum(r["steps"] for r in records),
        "fallbacks": {r.name.lower(): sum(x["fallbacks"][r.name.lower()] for x in records) for r in FALLBACK_RUNGS},
        "worst_step_ms": float(max(r["worst_step_ms"] for r in records)) if records else None,
        "failed_attempts": sum(r["failed_attempts"] for r in records),
        "injected_faults": {**faults, "total": sum(faults.values())},
        "unhandled_failures": sum(r["unhandled_failures"] for r in records),
    }


def check_request(agent: str, families_: list[Family], episodes_per_family: int, duration_s: float,
                  fault_rate: float) -> None:
    """Refuse bad input with one line naming the flag and what is allowed."""
    if agent not in STRESSED_AGENTS:
        raise ConfigError(f"--agent: unknown agent '{agent}'; allowed: {', '.join(STRESSED_AGENTS)}")
    if episodes_per_family < 1:
        raise ConfigError(f"--episodes-per-family: must be >= 1, got {episodes_per_family}")
    if not duration_s >= 10.0:
        raise ConfigError(f"--duration: must be >= 10 s (room for every family's event), got {duration_s}")
    if not 0.0 <= fault_rate <= 1.0:
        raise ConfigError(f"--fault-rate: must be in [0, 1], got {fault_rate}")
    if not families_:
        raise ConfigError("--families: none given")


def tasks_for(choice: AgentChoice, families_: list[Family], episodes_per_family: int, seed: int,
              duration_s: float, fault_rate: float) -> list[EpisodeTask]:
    return [EpisodeTask(choice, f.name, k, seed, duration_s, fault_rate)
            for f in families_ if unsupported(choice.agent, f) is None for k in range(episodes_per_family)]


def strip_timing(stress: dict[str, Any]) -> dict[str, Any]:
    """``stress.json`` without its one wall-clock entry per family (``worst_step_ms``): what a rerun with the
    same seed must reproduce exactly."""
    def strip(entry: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in entry.items() if k != "worst_step_ms"}
    return {"total": strip(stress["total"]),
            "families": {name: strip(entry) for name, entry in stress["families"].items()}}

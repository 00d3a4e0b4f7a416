"""``tendency falsify``: search each stress family's parameter box for the episode the agent handles worst.

The random suite (:mod:`~tendency.stress.suite`) draws its episodes at random; this module lets Optuna choose
them. For every family, a study minimises :func:`objective` over the family's box
(:meth:`~tendency.stress.families.Family.box`: the ranges the random suite draws from) with Optuna's CMA-ES
sampler (default) or TPE, seeded from the run seed and the family's name. Trials are asked and told in
batches of ``batch``; a batch's episodes run serially or as Ray tasks (:func:`~tendency.fanout.map_tasks`), and
because the batch size, not ``--jobs``, decides what the sampler has seen, a run is the same serial or on Ray.

Trial ``k`` of a family drives the episode of the chosen parameters with the traffic, perception-noise and
solver-fault streams of the random suite's episode ``k`` of that family and seed
(:func:`~tendency.stress.runner.episode_streams`), so it is fixed by (run seed, family, trial, parameters).
Every trial is written as a case file (:func:`case_document`), JSON only, which
:func:`replay_case` (``tendency evaluate --case FILE``) drives again bit for bit.

``DIR/config.yaml``      the resolved request: agent, checkpoint, families with their boxes, budget, seed,
                         sampler, batch, episode length, planner settings, versions
``DIR/falsify.json``     ``{"objective": ..., "total": {...}, "families": {NAME: {...}}}``
``DIR/episodes.json``    every trial's record (the stress suite's record plus ``trial``, ``parameters``,
                         ``objective``, ``min_ttc_s``, ``closing_speed_mps``, ``ego_sha256``)
``DIR/falsify.md``       the same, readable (beside a random suite's ``stress.json`` if one is given)
``DIR/cases/FAMILY-TRIAL.json``  every trial as a replayable case
``DIR/episodes/FAMILY_TRIAL.npz``  the step logs of collided (or unhandled) trials
``DIR/run.json``         wall time and jobs
"""
from __future__ import annotations

import hashlib
import json
import pathlib
import platform
import time
import warnings
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from tendency import __version__
from tendency.errors import ConfigError
from tendency.perception.scene import D, HEADING, S, SPEED
from tendency.stress.families import BASE_SCENARIO, DEFAULT_FAULT_RATE, FAMILIES, STRESS_DURATION_S, Family, Param
from tendency.stress.runner import (AgentChoice, EpisodeTask, _cached_agent, build_agent, check_request,
                                    drive_episode, episode_config, summarise, unsupported)
from tendency.config import from_dict, to_dict, write_yaml
from tendency.evaluation.agents import evaluation_agent
from tendency.names import STRESSED_AGENTS
from tendency.fanout import check_jobs, map_tasks, ray_session, uses_ray
from tendency.outdir import check_out_dir
from tendency.scenarios.config import ScenarioConfig

CASE_FORMAT = "tendency-falsify-case"
CASE_VERSION = 1
SAMPLERS = ("cmaes", "tpe")
MAX_BUDGET = 10_000  # searched episodes per family (every trial's record is held for the summary)
DEFAULT_BATCH = 4  # trials asked, run and told together (the unit of parallelism; it fixes what a run samples)

# The objective's tiers: lower is worse, and every tier is below the one before it.
UNHANDLED_SCORE = -1000.0  # an exception or non-finite control reached the vehicle, or a fault went unanswered
AT_FAULT_OFFSET = -100.0  # an at-fault contact scores AT_FAULT_OFFSET - closing speed [m/s]
CONTACT_OFFSET = -10.0  # a contact the ego is not to blame for: CONTACT_OFFSET - closing speed
OFF_ROAD_SCORE = -1.0  # a road departure without contact
SEVERITY_CAP_MPS = 80.0  # closing speeds are capped here so that the tiers cannot overlap

OBJECTIVE = ("min_gap_m: the episode's smallest bumper-to-bumper gap [m] (>= 0) if nothing went wrong; "
             f"a road departure {OFF_ROAD_SCORE:g}; a contact not at fault {CONTACT_OFFSET:g} - closing speed [m/s]; "
             f"an at-fault contact {AT_FAULT_OFFSET:g} - closing speed; an unhandled failure {UNHANDLED_SCORE:g}; "
             "minimised")


def objective(record: Mapping[str, Any]) -> float:
    """The score a trial's episode gets (lower is worse; :data:`OBJECTIVE` says it in words)."""
    closing = min(float(record.get("closing_speed_mps") or 0.0), SEVERITY_CAP_MPS)
    if record["unhandled_failures"]:
        return UNHANDLED_SCORE
    if record["collided"]:
        return (AT_FAULT_OFFSET if record["at_fault_collision"] else CONTACT_OFFSET) - closing
    if record["off_road"]:
        return OFF_ROAD_SCORE
    gap = float(record["min_distance_m"])
    return max(gap, 0.0) if np.isfinite(gap) else 0.0


def _velocity(states: np.ndarray) -> np.ndarray:
    """(n, 2) velocity [m/s] along s and d of states [s, d, heading, speed]."""
    return np.stack([states[:, SPEED] * np.cos(states[:, HEADING]), states[:, SPEED] * np.sin(states[:, HEADING])], 1)


def min_ttc_s(ego: list[np.ndarray], traffic: list[np.ndarray], sizes: np.ndarray | None, ego_size: tuple[float, float]
              ) -> float:
    """The smallest time to collision [s] over the episode: per step, for every vehicle ahead whose box overlaps
    the ego's sideways, its bumper gap over the closing speed along the road, both driving on at constant speed
    (inf if the ego never closed in on anything)."""
    best = np.inf
    length, width = ego_size
    for e, tr in zip(ego, traffic):
        tr = np.asarray(tr, dtype=float).reshape(-1, 4)
        if not tr.shape[0]:
            continue
        size = sizes if sizes is not None and sizes.shape[0] == tr.shape[0] else np.tile([length, width], (len(tr), 1))
        ahead = tr[:, S] > e[S]
        beside = np.abs(tr[:, D] - e[D]) < (width + size[:, 1]) / 2.0
        gap = tr[:, S] - e[S] - (length + size[:, 0]) / 2.0
        closing = e[SPEED] * np.cos(e[HEADING]) - tr[:, SPEED] * np.cos(tr[:, HEADING])
        hit = ahead & beside & (closing > 1e-6)
        if np.any(hit):
            best = min(best, float(np.min(np.maximum(gap[hit], 0.0) / closing[hit])))
    return best


def _closing_speed(ego: list[np.ndarray], traffic: list[np.ndarray]) -> float:
    """Relative speed [m/s] between the ego and the nearest vehicle at the episode's last step (a contact's
    severity)."""
    if not ego or not traffic or not np.asarray(traffic[-1]).size:
        return 0.0
    e = np.asarray(ego[-1], dtype=float).reshape(1, 4)
    tr = np.asarray(traffic[-1], dtype=float).reshape(-1, 4)
    nearest = int(np.argmin(np.hypot(tr[:, S] - e[0, S], tr[:, D] - e[0, D])))
    return float(np.linalg.norm(_velocity(e)[0] - _velocity(tr[nearest:nearest + 1])[0]))


def ego_digest(episode_log) -> str:
    """SHA-256 of the ego's states and applied controls, step by step (what a replay must reproduce exactly)."""
    h = hashlib.sha256()
    h.update(np.asarray(episode_log.ego, dtype=np.float64).tobytes())
    h.update(np.asarray(episode_log.control, dtype=np.float64).tobytes())
    return h.hexdigest()


def _finish(record: dict[str, Any], config, keep_log: bool) -> dict[str, Any]:
    """Add the falsifier's measures to a driven episode's record (the step log stays only if ``keep_log``, or
    if the episode collided or failed)."""
    episode_log = record.pop("log")
    sizes = record.pop("traffic_size", None)
    ttc = min_ttc_s(episode_log.ego, episode_log.traffic, sizes, (config.vehicle.length, config.vehicle.width))
    record["min_ttc_s"] = ttc if np.isfinite(ttc) else None  # None: never closed in on anything ahead
    record["closing_speed_mps"] = _closing_speed(episode_log.ego, episode_log.traffic) if record["collided"] else 0.0
    record["objective"] = objective(record)
    record["ego_sha256"] = ego_digest(episode_log)
    if keep_log or record["collided"] or record["unhandled_failures"]:
        record["log"] = episode_log
    return record


# ------------------------------------------------------------------------------------------------ one trial
@dataclass(frozen=True)
class TrialTask:
    """One trial's episode (a Ray task's argument: small and picklable)."""

    episode: EpisodeTask  # family, index = the trial's number, run seed, episode length, fault rate
    parameters: tuple[tuple[str, Any], ...]


def run_trial(task: TrialTask) -> dict[str, Any]:
    """Drive one trial's episode; returns its record (with its step log under ``"log"`` if it collided)."""
    config, setup, traffic_seed, noise, faults = episode_config(task.episode, dict(task.parameters))
    agent = _cached_agent(task.episode.agent, config.n_lanes)
    record = drive_episode(task.episode, config, setup, agent, traffic_seed, noise, faults, keep_log=True)
    record.update(trial=task.episode.index, parameters=dict(task.parameters))
    return _finish(record, config, keep_log=False)


# ------------------------------------------------------------------------------------------------ the search
def make_sampler(name: str, seed: int, family: str):
    """Optuna's sampler ``name`` (cmaes | tpe), seeded from the run seed and the family's name."""
    import optuna

    if name not in SAMPLERS:
        raise ConfigError(f"--sampler: unknown sampler '{name}'; allowed: {', '.join(SAMPLERS)}")
    sampler_seed = int(np.random.SeedSequence([seed, zlib.crc32(family.encode())]).generate_state(1)[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Optuna's experimental-feature warnings
        if name == "cmaes":
            # categorical dimensions (and one-dimensional boxes, which CMA-ES does not search) fall back to the
            # seeded random sampler of the same seed
            return optuna.samplers.CmaEsSampler(seed=sampler_seed, warn_independent_sampling=False)
        return optuna.samplers.TPESampler(seed=sampler_seed, n_startup_trials=5)


def _suggest(trial, box: tuple[Param, ...]) -> dict[str, Any]:
    values: dict[str, Any] = {}
    for p in box:
        if p.fixed:
            values[p.name] = p.low
        elif p.kind == "float":
            values[p.name] = float(trial.suggest_float(p.name, p.low, p.high))
        elif p.kind == "int":
            values[p.name] = int(trial.suggest_int(p.name, p.low, p.high))
        else:
            values[p.name] = trial.suggest_categorical(p.name, list(p.choices))
    return values


def searchable(agent: str, family: Family, duration_s: float) -> str | None:
    """Why ``family`` cannot be searched for ``agent`` (None: it can)."""
    if not any(not p.fixed for p in family.box(duration_s)):
        return "it has no parameter box to search (its randomness is its noise or fault stream: use tendency stress)"
    return unsupported(agent, family)


def check_falsify(choice: AgentChoice, families_: list[Family], budget: int, duration_s: float, sampler: str,
                  batch: int) -> None:
    """Refuse bad input with one line naming the flag and what is allowed."""
    check_request(choice.agent, families_, 1, duration_s, DEFAULT_FAULT_RATE)
    if not 1 <= budget <= MAX_BUDGET:
        raise ConfigError(f"--budget: must be >= 1 and <= {MAX_BUDGET} (episodes per family), got {budget}")
    if sampler not in SAMPLERS:
        raise ConfigError(f"--sampler: unknown sampler '{sampler}'; allowed: {', '.join(SAMPLERS)}")
    if batch < 1:
        raise ConfigError(f"--batch: must be >= 1, got {batch}")
    for f in families_:
        why = searchable(choice.agent, f, duration_s)
        if why:
            allowed = [g.name for g in FAMILIES.values() if searchable(choice.agent, g, duration_s) is None]
            raise ConfigError(f"--family: cannot search '{f.name}' for --agent {choice.agent}: {why}; "
                              f"allowed: {', '.join(allowed)}")


def default_families(agent: str, duration_s: float) -> list[Family]:
    """Every family that can be searched for ``agent``."""
    return [f for f in FAMILIES.values() if searchable(agent, f, duration_s) is None]


def read_stress_json(path: pathlib.Path | None) -> dict[str, Any] | None:
    """A random suite's ``stress.json`` (the file or its run directory) to set beside the search, or None."""
    if path is None:
        return None
    path = path / "stress.json" if path.is_dir() else path
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--stress: cannot read a stress.json from {path}: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("families"), dict):
        raise ConfigError(f"--stress: {path} is not a tendency stress.json (no 'families')")
    return data


def run_falsify(choice: AgentChoice, families_: list[Family], *, budget: int, seed: int, out: pathlib.Path,
                duration_s: float, sampler: str = "cmaes", batch: int = DEFAULT_BATCH, jobs: int = 1,
                address: str | None = None, stress: dict[str, Any] | None = None,
                on_trial: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Check everything, write the config, search every family (``budget`` episodes each), write the results;
    returns the content of falsify.json."""
    import optuna

    check_falsify(choice, families_, budget, duration_s, sampler, batch)
    check_jobs(jobs, address)
    check_out_dir(out)
    setups: dict[int, Any] = {}

    def agent_setup(n_lanes: int):
        if n_lanes not in setups:  # loads and checks the checkpoint (or shipped model) before any work
            setups[n_lanes] = build_agent(choice, n_lanes)  # as the workers build theirs
        return setups[n_lanes]

    setup3 = agent_setup(3)
    out.mkdir(parents=True, exist_ok=True)
    write_yaml(out / "config.yaml", {
        "command": "falsify",
        "agent": choice.agent,
        **setup3.config_entries(),
        "families": {f.name: {"description": f.description, "ranges": dict(f.ranges),
                              "box": [_param_entry(p) for p in f.box(duration_s)]} for f in families_},
        "budget_per_family": budget,
        "seed": seed,
        "sampler": sampler,
        "batch": batch,
        "objective": OBJECTIVE,
        "duration_s": duration_s,
        "fault_rate": DEFAULT_FAULT_RATE,
        "base_scenario": {"name": BASE_SCENARIO[0], "variant": BASE_SCENARIO[1]},
        "planner_config": to_dict(setup3.planner_config),
        "planner_overrides": dict(choice.planner),
        "versions": _versions(),
    })
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    (out / "cases").mkdir(exist_ok=True)
    started = time.perf_counter()
    records: list[dict[str, Any]] = []
    with (ray_session(jobs, address) if uses_ray(jobs, address) else _nothing()):
        for family in families_:
            box = family.box(duration_s)
            study = optuna.create_study(direction="minimize", sampler=make_sampler(sampler, seed, family.name))
            done = 0
            while done < budget:
                trials = [study.ask() for _ in range(min(batch, budget - done))]
                tasks = [TrialTask(EpisodeTask(choice, family.name, t.number, seed, duration_s, DEFAULT_FAULT_RATE),
                                   tuple(_suggest(t, box).items())) for t in trials]
                results = map_tasks(run_trial, tasks, jobs=jobs, address=address,
                                    on_result=(lambda k, r: on_trial(r)) if on_trial else None)
                for t, task, r in zip(trials, tasks, results):
                    study.tell(t, r["objective"])
                    config, _, _, _, _ = episode_config(task.episode, dict(task.parameters))
                    case = case_document(choice, agent_setup(config.n_lanes), task, r, config)
                    (out / "cases" / case_name(r)).write_text(json.dumps(case, indent=1))
                    _save_log(out, r)
                    records.append(r)
                done += len(trials)
    wall_s = time.perf_counter() - started
    result = summary(records, families_, stress)
    (out / "falsify.json").write_text(json.dumps(result, indent=2))
    (out / "episodes.json").write_text(json.dumps(records, indent=1))
    (out / "run.json").write_text(json.dumps({"wall_time_s": wall_s, "jobs": jobs, "ray": uses_ray(jobs, address),
                                              "ray_address": address, "trials": len(records)}, indent=2))
    (out / "falsify.md").write_text(falsify_markdown(result, choice.agent, seed=seed, budget=budget,
                                                     sampler=sampler, duration_s=duration_s))
    return result


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *exc) -> bool:
        return False


def _param_entry(p: Param) -> dict[str, Any]:
    if p.kind == "categorical":
        return {"name": p.name, "kind": p.kind, "choices": list(p.choices)}
    return {"name": p.name, "kind": p.kind, "low": p.low, "high": p.high, **({"fixed": True} if p.fixed else {})}


def _versions() -> dict[str, str]:
    import optuna

    return {"tendency": __version__, "optuna": optuna.__version__, "python": platform.python_version()}


def case_name(record: Mapping[str, Any]) -> str:
    return f"{record['family']}-{record['trial']:04d}.json"


def _save_log(out: pathlib.Path, record: dict[str, Any]) -> None:
    episode_log = record.pop("log", None)
    if episode_log is None:
        return
    (out / "episodes").mkdir(exist_ok=True)
    name = f"{record['family']}_{record['trial']:04d}"
    episode_log.save(out / "episodes", record["trial"])
    for suffix in (".npz", ".csv"):
        (out / "episodes" / f"episode_{record['trial']:03d}{suffix}").rename(out / "episodes" / f"{name}{suffix}")
    record["log_file"] = f"episodes/{name}.npz"


# ------------------------------------------------------------------------------------------------ summary
def summary(records: list[dict[str, Any]], families_: list[Family], stress: dict[str, Any] | None = None
            ) -> dict[str, Any]:
    """The content of falsify.json."""
    def entry(rs: list[dict[str, Any]]) -> dict[str, Any]:
        base = summarise(rs)
        keep = ("episodes", "collisions", "at_fault_collisions", "at_fault_nuplan_collisions", "off_road", "completed", "min_distance_m",
                "unhandled_failures", "fallbacks")
        ttc = [r["min_ttc_s"] for r in rs if r["min_ttc_s"] is not None]
        e = {k: base[k] for k in keep}
        e["min_ttc_s"] = float(min(ttc)) if ttc else None
        if rs:
            worst = min(rs, key=lambda r: (r["objective"], r["trial"]))
            e["worst"] = {"objective": worst["objective"], "trial": worst["trial"], "family": worst["family"],
                          "parameters": worst["parameters"], "traffic_seed": worst["seed"],
                          "outcome": _outcome(worst), "case": f"cases/{case_name(worst)}"}
            hits = [r["trial"] for r in rs if r["collided"]]
            e["first_collision_trial"] = min(hits) if hits else None
        return e

    result: dict[str, Any] = {"objective": OBJECTIVE, "total": entry(records), "families": {}}
    for f in families_:
        e = entry([r for r in records if r["family"] == f.name])
        if stress is not None and f.name in stress["families"]:
            e["random_suite"] = {k: stress["families"][f.name].get(k) for k in
                                 ("episodes", "collisions", "at_fault_collisions", "min_distance_m")}
        result["families"][f.name] = e
    return result


def _outcome(r: Mapping[str, Any]) -> str:
    if r["unhandled_failures"]:
        return "unhandled failure"
    if r["collided"]:
        return "at-fault collision" if r["at_fault_collision"] else "collision (not at fault)"
    return "road departure" if r["off_road"] else "no contact"


def _num(value, fmt: str = "{:.2f}") -> str:
    return "-" if value is None else fmt.format(value)


def falsify_markdown(result: dict[str, Any], agent: str, *, seed: int, budget: int, sampler: str,
                     duration_s: float) -> str:
    lines = [f"# Falsification: `{agent}`", "",
             f"Seed {seed}; {budget} searched episodes of {duration_s:g} s per family; sampler `{sampler}`. "
             f"Objective (minimised): {OBJECTIVE}.", "",
             "| family | episodes | collisions | at fault | min gap [m] | min TTC [s] | worst objective | worst case "
             "| random suite: episodes / collisions / at fault / min gap [m] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, e in list(result["families"].items()) + [("**total**", result["total"])]:
        rs = e.get("random_suite")
        random = (f"{rs['episodes']} / {rs['collisions']} / {rs['at_fault_collisions']} / "
                  f"{_num(rs['min_distance_m'])}" if rs else "-")
        worst = e.get("worst")
        lines.append(f"| {name} | {e['episodes']} | {e['collisions']} | {e['at_fault_collisions']} | "
                     f"{_num(e['min_distance_m'])} | {_num(e['min_ttc_s'])} | "
                     f"{_num(worst['objective']) if worst else '-'} | "
                     f"{('`' + worst['case'] + '` (' + worst['outcome'] + ')') if worst else '-'} | {random} |")
    lines += ["", "## Worst parameters per family", ""]
    for name, e in result["families"].items():
        w = e.get("worst")
        if w:
            params = ", ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in w["parameters"].items())
            lines.append(f"- `{name}` trial {w['trial']} (traffic seed {w['traffic_seed']}): {w['outcome']}, "
                         f"objective {w['objective']:.2f}; {params}; replay: `tendency evaluate --case "
                         f"DIR/{w['case']} --out DIR2`")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------ case files
def case_document(choice: AgentChoice, agent_setup, task: TrialTask, record: Mapping[str, Any], config
                  ) -> dict[str, Any]:
    """A trial as a self-contained JSON case: who drove (agent, checkpoint and its identity, resolved planner),
    which episode (family, parameters, run seed and trial: the streams; the resolved scenario), what happened."""
    ep = task.episode
    return {
        "format": CASE_FORMAT,
        "version": CASE_VERSION,
        "agent": choice.agent,
        "checkpoint": choice.checkpoint,
        "agent_identity": _identity(agent_setup),
        "family": ep.family,
        "trial": ep.index,
        "parameters": dict(task.parameters),
        "run_seed": ep.seed,  # with family and trial: the traffic, noise and fault streams (episode_streams)
        "traffic_seed": record["seed"],
        "duration_s": ep.duration_s,
        "fault_rate": ep.fault_rate,
        "base_scenario": {"name": BASE_SCENARIO[0], "variant": BASE_SCENARIO[1]},
        "planner_overrides": dict(choice.planner),
        "scenario_config": to_dict(config),
        "planner_config": to_dict(agent_setup.planner_config),
        "outcome": {k: record[k] for k in ("collided", "at_fault_collision", "off_road", "unhandled_failures",
                                           "end_reason", "steps", "min_distance_m", "min_ttc_s", "objective",
                                           "ego_sha256")},
        "versions": _versions(),
    }


def _identity(agent_setup) -> Any:
    """The policy a setup drives, as JSON data: the checkpoint's record (seed, steps, selection, features) with
    its file named by content (SHA-256 of its bytes), not by where it lies on this machine."""
    entries = json.loads(json.dumps(agent_setup.config_entries(), default=str))
    record = entries.get("checkpoint")
    if isinstance(record, dict) and record.get("path"):
        path = pathlib.Path(record.pop("path"))
        record["file"] = path.name
        record["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
    return entries


def read_case(path: pathlib.Path) -> dict[str, Any]:
    """A case file's content, checked (JSON only; ConfigError naming ``--case`` otherwise)."""
    try:
        case = json.loads(pathlib.Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"--case: cannot read {path} as a JSON case file: {exc}") from None
    if not isinstance(case, dict) or case.get("format") != CASE_FORMAT:
        raise ConfigError(f"--case: {path} is not a {CASE_FORMAT} file (format: "
                          f"{case.get('format') if isinstance(case, dict) else None!r})")
    if case.get("version") != CASE_VERSION:
        raise ConfigError(f"--case: {path} has version {case.get('version')!r}; allowed: {CASE_VERSION}")
    missing = [k for k in ("agent", "family", "trial", "parameters", "run_seed", "duration_s", "planner_config",
                           "scenario_config") if k not in case]
    if missing:
        raise ConfigError(f"--case: {path} lacks '{missing[0]}'")
    if case["family"] not in FAMILIES:
        raise ConfigError(f"--case: family '{case['family']}' is unknown; allowed: {', '.join(FAMILIES)}")
    if not isinstance(case["parameters"], dict):
        raise ConfigError(f"--case: {path}: 'parameters' must be a mapping")

    if case["agent"] not in STRESSED_AGENTS:
        raise ConfigError(f"--case: agent '{case['agent']}' is unknown; allowed: {', '.join(STRESSED_AGENTS)}")
    return case


@dataclass
class Replay:
    """A replayed case: its record, its step log, and how it compares with the case's recorded outcome."""

    record: dict[str, Any]
    log: Any
    differences: dict[str, tuple[Any, Any]]  # outcome key -> (recorded, replayed); empty: reproduced exactly
    notes: list[str]


def replay_case(case: Mapping[str, Any], *, pinned: bool = True, checkpoint: str | None = None,
                planner: Mapping[str, Any] | None = None) -> Replay:
    """Drive a case's episode again. ``pinned``: with the planner and scenario settings the case recorded (a
    bit-for-bit reproduction); otherwise with today's default planner (the case's planner overrides dropped)
    and today's scenario settings for its family and parameters: a regression test of today's planner.
    ``checkpoint`` replaces the case's policy; ``planner`` settings go over the planner's."""
    notes: list[str] = []
    ckpt = checkpoint if checkpoint is not None else case.get("checkpoint")
    overrides = dict(case.get("planner_overrides") or {})
    task = EpisodeTask(AgentChoice(case["agent"], ckpt, tuple(overrides.items())), case["family"], int(case["trial"]),
                       int(case["run_seed"]), float(case["duration_s"]), float(case.get("fault_rate", DEFAULT_FAULT_RATE)))
    today, setup, traffic_seed, noise, faults = episode_config(task, dict(case["parameters"]))
    config = today
    if pinned:
        config = from_dict(ScenarioConfig, dict(case["scenario_config"]), where="case scenario_config")
        if config != today:
            notes.append("the scenario's defaults differ from the case's; driving the case's recorded settings")
    if case.get("traffic_seed") is not None and int(case["traffic_seed"]) != traffic_seed:
        notes.append(f"the traffic seed derived today ({traffic_seed}) differs from the case's ({case['traffic_seed']})")
    name, variant = BASE_SCENARIO
    planner_section = dict(case["planner_config"]) if pinned else {}
    planner_section.update(planner or {})
    sections = {"scenario": {"n_lanes": config.n_lanes}, "planner": planner_section}
    # built as the stress workers build theirs (runner.build_agent), with the planner settings pinned
    built = evaluation_agent(task.agent.flags(config.n_lanes), scenario=name, variant=variant,
                             duration_s=STRESS_DURATION_S, sections=sections)
    identity = _identity(built)
    if case.get("agent_identity") is not None and identity != case["agent_identity"]:
        notes.append("the policy differs from the case's (checkpoint identity)")
    record = drive_episode(task, config, setup, built.agent, traffic_seed, noise, faults, keep_log=True)
    record.update(trial=task.index, parameters=dict(case["parameters"]))
    record = _finish(record, config, keep_log=True)
    episode_log = record.pop("log")
    recorded = case.get("outcome") or {}
    differences = {k: (recorded[k], record[k]) for k in recorded if k in record and not _same(recorded[k], record[k])}
    return Replay(record=record, log=episode_log, differences=differences, notes=notes)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return True
    return a == b


def write_replay(case_path: pathlib.Path, case: Mapping[str, Any], replay: Replay, out: pathlib.Path) -> None:
    """``DIR/case.json`` (the case), ``DIR/episode.json`` (the replayed record), ``DIR/replay.json`` (whether it
    reproduced the case and where not) and ``DIR/episodes/episode_000.npz`` (its step log)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "case.json").write_text(json.dumps(case, indent=1))
    (out / "episode.json").write_text(json.dumps(replay.record, indent=1))
    (out / "replay.json").write_text(json.dumps({
        "case": str(case_path), "reproduced": not replay.differences,
        "differences": {k: {"case": a, "replay": b} for k, (a, b) in replay.differences.items()},
        "notes": replay.notes}, indent=2))
    (out / "episodes").mkdir(exist_ok=True)
    replay.log.save(out / "episodes", 0)

"""Run the stress suite for one agent and write its directory; rerun on the same directory, it continues.

``DIR/config.yaml``  the resolved request: agent (and the checkpoint it loaded), families with their ranges,
                     seeds, episode length, fault rate, the base scenario and planner settings, versions, and the
                     command's own values (``request``, what ``--resume DIR`` reruns)
``DIR/records/``     one ``FAMILY_KKK.json`` per finished episode, written atomically as the episode finishes:
                     a run that stops (Ctrl-C, a crash, a lost machine) keeps every finished episode, and the
                     same command again (or ``tendency stress --resume DIR``) drives only the missing ones
``DIR/stress.json``  ``{"total": {...}, "families": {NAME: {...}}}`` (:func:`~tendency.stress.runner.summarise`)
``DIR/episodes.json`` every episode's record: what its family drew and what happened, in task order
``DIR/stress.md``    the same, readable
``DIR/run.json``     wall time, jobs, Ray address, episodes driven and reused (the only entries that differ
                     between identical reruns, with ``worst_step_ms``)
``DIR/episodes/``    the step logs of collided episodes (``FAMILY_K.npz``/``.csv``), for investigation

An episode is a pure function of (seed, family, index) and the settings, so a resumed run's ``stress.json``
is the one an uninterrupted run writes. Continuing is allowed only where every setting in ``config.yaml``
matches (the planner's and scenario's resolved settings included), except ``--families`` and
``--episodes-per-family``: a run can be grown in chunks (100 per family, then 300 with the same command).
"""
from __future__ import annotations

import contextlib
import json
import os
import pathlib
import platform
import time
from collections.abc import Callable
from typing import Any

import yaml

from tendency import __version__
from tendency.config import read_yaml, to_dict
from tendency.errors import ConfigError
from tendency.fanout import check_jobs, map_tasks, ray_session, uses_ray
from tendency.stress.families import BASE_SCENARIO, Family, families
from tendency.stress.report import stress_markdown
from tendency.outdir import check_writable
from tendency.stress.runner import (AgentChoice, EpisodeTask, build_agent, check_request, run_stress_episode,
                                    summarise, tasks_for, unsupported)

RECORDS = "records"  # DIR/records/FAMILY_KKK.json, one finished episode each
GROWABLE = ("families", "episodes_per_family", "versions", "request")  # may differ when a run continues


def run_stress(choice: AgentChoice, families_: list[Family], *, episodes_per_family: int, seed: int, out: pathlib.Path,
               duration_s: float, fault_rate: float, jobs: int = 1, address: str | None = None,
               on_episode: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Check everything, write the config, run the episodes not yet in ``out`` (serially or on Ray), write the
    results over all of them; returns the content of stress.json."""
    check_request(choice.agent, families_, episodes_per_family, duration_s, fault_rate)
    check_jobs(jobs, address)  # a cluster address that does not answer ends here
    _check_out_kind(out)
    setup = build_agent(choice, 3, duration_s)  # loads and checks the checkpoint (or shipped model) before any work
    config = {
        "command": "stress",
        "agent": choice.agent,
        **setup.config_entries(),
        "families": {f.name: {"description": f.description, "ranges": dict(f.ranges),
                              **({"skipped": unsupported(choice.agent, f)} if unsupported(choice.agent, f) else {})}
                     for f in families_},
        "episodes_per_family": episodes_per_family,
        "seed": seed,
        "duration_s": duration_s,
        "fault_rate": fault_rate,
        "base_scenario": {"name": BASE_SCENARIO[0], "variant": BASE_SCENARIO[1]},
        "scenario_config": to_dict(setup.scenario_config),
        "planner_config": to_dict(setup.planner_config),
        "planner_overrides": dict(choice.planner),
        "versions": {"tendency": __version__, "python": platform.python_version()},
        "request": {"agent": choice.agent, "checkpoint": choice.checkpoint, "planner": dict(choice.planner),
                    "families": [f.name for f in families_], "episodes_per_family": episodes_per_family,
                    "seed": seed, "duration_s": duration_s, "fault_rate": fault_rate},
    }
    config_text = yaml.safe_dump(to_dict(config), sort_keys=False)
    _check_continuable(out, yaml.safe_load(config_text))
    tasks = tasks_for(choice, families_, episodes_per_family, seed, duration_s, fault_rate)
    done = _finished_records(out, tasks)
    todo = [t for t in tasks if _key(t) not in done]
    started = time.perf_counter()

    def finished(k: int, record: dict[str, Any]) -> None:
        done[_key(todo[k])] = _store_record(out, record)
        if on_episode:
            on_episode(record)

    # Ray is joined (a cluster) or started before the first file is written: a refused connection leaves no trace
    with ray_session(jobs, address) if todo and uses_ray(jobs, address) else contextlib.nullcontext():
        (out / RECORDS).mkdir(parents=True, exist_ok=True)
        _write_atomic(out / "config.yaml", config_text)
        map_tasks(run_stress_episode, todo, jobs=jobs, address=address, on_result=finished)
    wall_s = time.perf_counter() - started
    records = [done[_key(t)] for t in tasks]
    stress = {
        "total": summarise(records),
        "families": {f.name: ({**summarise([r for r in records if r["family"] == f.name]),
                               "driver": sorted({r["driver"] for r in records if r["family"] == f.name})}
                              if unsupported(choice.agent, f) is None
                              else {"episodes": 0, "skipped": unsupported(choice.agent, f)})
                     for f in families_},
    }
    _write_atomic(out / "stress.json", json.dumps(stress, indent=2))
    _write_atomic(out / "episodes.json", json.dumps(records, indent=1))
    _write_atomic(out / "run.json", json.dumps({"wall_time_s": wall_s, "jobs": jobs, "ray": uses_ray(jobs, address),
                                                "ray_address": address, "tasks": len(tasks), "driven": len(todo),
                                                "reused": len(tasks) - len(todo)}, indent=2))
    _write_atomic(out / "stress.md", stress_markdown(stress, records, choice.agent, families_, seed=seed,
                                                     duration_s=duration_s, fault_rate=fault_rate))
    return stress


def resume_request(out: pathlib.Path) -> dict[str, Any]:
    """The arguments of :func:`run_stress` (all but ``out``, ``jobs``, ``address``) that wrote the run in ``out``,
    from its ``config.yaml`` (``--resume DIR``)."""
    path = out / "config.yaml"
    if not path.is_file():
        raise ConfigError(f"--resume: '{out}' holds no stress run (no config.yaml)")
    request = read_yaml(path, what="--resume").get("request")
    keys = ("agent", "checkpoint", "planner", "families", "episodes_per_family", "seed", "duration_s", "fault_rate")
    if read_yaml(path, what="--resume").get("command") != "stress" or not isinstance(request, dict) or \
            any(k not in request for k in keys):
        raise ConfigError(f"--resume: '{out}' is not a resumable stress run (its config.yaml has no request)")
    return {"choice": AgentChoice(request["agent"], request["checkpoint"], tuple((request["planner"] or {}).items())),
            "families_": families(list(request["families"])),
            "episodes_per_family": int(request["episodes_per_family"]),
            "seed": int(request["seed"]), "duration_s": float(request["duration_s"]),
            "fault_rate": float(request["fault_rate"])}


def _key(task: EpisodeTask) -> tuple[str, int]:
    return task.family, task.index


def _record_path(out: pathlib.Path, family: str, index: int) -> pathlib.Path:
    return out / RECORDS / f"{family}_{index:03d}.json"


def _check_out_kind(out: pathlib.Path) -> None:
    """Refuse an ``--out`` that is a file, lies under one or cannot be created (:func:`check_writable`), or a
    non-empty directory that is not a stress run this one can continue."""
    check_writable(out)
    if not out.exists():
        return
    if not out.is_dir():
        raise ConfigError(f"--out '{out}' exists and is not a directory; choose a new directory")
    if not any(out.iterdir()):
        return
    config = out / "config.yaml"
    if not config.is_file() or read_yaml(config, what="--out").get("command") != "stress":
        raise ConfigError(f"--out '{out}' already exists and is not empty; choose a new directory")
    if not (out / RECORDS).is_dir() and (out / "stress.json").exists():
        raise ConfigError(f"--out '{out}' holds a finished stress run without per-episode records (written before "
                          "runs could continue); choose a new directory")


def _check_continuable(out: pathlib.Path, config: dict[str, Any]) -> None:
    """Refuse to continue a stress run in ``out`` whose settings differ from ``config`` (one line, the first
    differing setting named)."""
    path = out / "config.yaml"
    if not path.is_file():
        return
    stored = read_yaml(path, what="--out")
    for key in sorted(set(stored) | set(config), key=lambda k: (k not in config, k)):
        if key in GROWABLE:
            continue
        where = _first_difference(stored.get(key), config.get(key), key)
        if where is not None:
            dotted, before, now = where
            raise ConfigError(f"--out '{out}' holds a stress run with other settings ({dotted}: {_short(before)} "
                              f"there, {_short(now)} now); rerun it with its own settings (or --resume DIR) to "
                              "continue it, or choose a new directory")


def _first_difference(a: Any, b: Any, path: str) -> tuple[str, Any, Any] | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            found = _first_difference(a.get(k), b.get(k), f"{path}.{k}")
            if found is not None:
                return found
        return None
    return None if a == b else (path, a, b)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _finished_records(out: pathlib.Path, tasks: list[EpisodeTask]) -> dict[tuple[str, int], dict[str, Any]]:
    """The records already in ``out/records`` of these tasks (an unreadable one counts as not finished)."""
    found = {}
    for task in tasks:
        path = _record_path(out, task.family, task.index)
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(record, dict) and (record.get("family"), record.get("index")) == _key(task):
            found[_key(task)] = record
    return found


def _store_record(out: pathlib.Path, record: dict[str, Any]) -> dict[str, Any]:
    """Save a finished episode: its step log (if it came back) under ``episodes/``, then its record, atomically.
    Returns the record as it reads back from the file (what a resumed run sees)."""
    log = record.pop("log", None)
    family, index = record["family"], record["index"]
    if log is not None:
        (out / "episodes").mkdir(exist_ok=True)
        log.save(out / "episodes", index)
        for suffix in (".npz", ".csv"):
            src = out / "episodes" / f"episode_{index:03d}{suffix}"
            os.replace(src, out / "episodes" / f"{family}_{index:03d}{suffix}")
        record["log_file"] = f"episodes/{family}_{index:03d}.npz"
    text = json.dumps(record)
    _write_atomic(_record_path(out, family, index), text)
    return json.loads(text)


def _write_atomic(path: pathlib.Path, text: str) -> None:
    """Write ``path`` so that it is either absent, the old content or the whole new content, never half of it."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)



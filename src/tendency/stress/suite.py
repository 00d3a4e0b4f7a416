"""Run the stress suite for one agent and write its directory.

``DIR/config.yaml``  the resolved request: agent (and the checkpoint it loaded), families with their ranges,
                     seeds, episode length, fault rate, the base scenario and planner settings, versions
``DIR/stress.json``  ``{"total": {...}, "families": {NAME: {...}}}`` (:func:`~tendency.stress.runner.summarise`)
``DIR/episodes.json`` every episode's record: what its family drew and what happened (``episodes.jsonl``: the
                     same records written as they finish, in completion order)
``DIR/stress.md``    the same, readable
``DIR/run.json``     wall time, jobs and Ray address (the only entries that differ between identical reruns,
                     with ``worst_step_ms``)
``DIR/episodes/``    the step logs of collided episodes (``FAMILY_K.npz``/``.csv``), for investigation
"""
from __future__ import annotations

import json
import pathlib
import platform
import time
from collections.abc import Callable
from typing import Any

from tendency import __version__
from tendency.config import to_dict, write_yaml
from tendency.fanout import check_jobs, map_tasks, uses_ray
from tendency.stress.families import BASE_SCENARIO, Family
from tendency.stress.report import stress_markdown
from tendency.stress.runner import (AgentChoice, build_agent, check_request, run_stress_episode, summarise, tasks_for,
                                    unsupported)


def run_stress(choice: AgentChoice, families_: list[Family], *, episodes_per_family: int, seed: int, out: pathlib.Path,
               duration_s: float, fault_rate: float, jobs: int = 1, address: str | None = None,
               on_episode: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Check everything, write the config, run the episodes (serially or on Ray), write the results; returns
    the content of stress.json."""
    from tendency.evaluation.runner import check_out_dir

    check_request(choice.agent, families_, episodes_per_family, duration_s, fault_rate)
    check_jobs(jobs, address)
    check_out_dir(out)
    setup = build_agent(choice, 3, duration_s)  # loads and checks the checkpoint (or shipped model) before any work
    tasks = tasks_for(choice, families_, episodes_per_family, seed, duration_s, fault_rate)
    out.mkdir(parents=True, exist_ok=True)
    write_yaml(out / "config.yaml", {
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
    })
    started = time.perf_counter()
    progress = out / "episodes.jsonl"  # one line per finished episode, in completion order (a long run's partial result)

    def finished(k: int, record: dict[str, Any]) -> None:
        with progress.open("a") as fh:
            fh.write(json.dumps({key: v for key, v in record.items() if key != "log"}) + "\n")
        if on_episode:
            on_episode(record)

    records = map_tasks(run_stress_episode, tasks, jobs=jobs, address=address, on_result=finished)
    wall_s = time.perf_counter() - started
    _save_logs(out, records)
    stress = {
        "total": summarise(records),
        "families": {f.name: ({**summarise([r for r in records if r["family"] == f.name]),
                               "driver": sorted({r["driver"] for r in records if r["family"] == f.name})}
                              if unsupported(choice.agent, f) is None
                              else {"episodes": 0, "skipped": unsupported(choice.agent, f)})
                     for f in families_},
    }
    (out / "stress.json").write_text(json.dumps(stress, indent=2))
    (out / "episodes.json").write_text(json.dumps(records, indent=1))
    (out / "run.json").write_text(json.dumps({"wall_time_s": wall_s, "jobs": jobs, "ray": uses_ray(jobs, address),
                                              "ray_address": address, "tasks": len(tasks)}, indent=2))
    (out / "stress.md").write_text(stress_markdown(stress, records, choice.agent, families_, seed=seed,
                                                   duration_s=duration_s, fault_rate=fault_rate))
    return stress


def _save_logs(out: pathlib.Path, records: list[dict[str, Any]]) -> None:
    """Write the step logs that came back (collided or unhandled episodes) and drop them from the records."""
    for r in records:
        log = r.pop("log", None)
        if log is not None:
            (out / "episodes").mkdir(exist_ok=True)
            log.save(out / "episodes", r["index"])
            for suffix in (".npz", ".csv"):
                src = out / "episodes" / f"episode_{r['index']:03d}{suffix}"
                src.rename(out / "episodes" / f"{r['family']}_{r['index']:03d}{suffix}")
            r["log_file"] = f"episodes/{r['family']}_{r['index']:03d}.npz"

"""Fingerprint what the agents do on a fixed set of short runs, to show that a change of the code's structure
left the driving unchanged (or to find the first run where it did not).

    python scripts/behaviour_fingerprint.py --out before.json          # on the old code
    python scripts/behaviour_fingerprint.py --out after.json           # on the new code
    python scripts/behaviour_fingerprint.py --compare before.json after.json

Each run goes through the Python API (``tendency.evaluate`` / ``tendency.stress``), as a user would drive it;
every episode's record is its summary plus a SHA-256 of its step log's ego states, applied controls, planner
rungs and tendencies, so "identical" means identical to the last bit, step by step. Timings (solve times, wall
time) are left out: they are the machine's, not the code's.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import pathlib
import sys
import tempfile

import numpy as np

# (name, evaluate arguments): every agent, the simulators, a lane-changing and a lane-keeping policy
RUNS = [
    ("mpc-paper", dict(agent="mpc", scenario="dense-highway", variant="paper", episodes=2, duration=20)),
    ("learned-paper", dict(agent="tendency", scenario="dense-highway", variant="paper", episodes=2, duration=20)),
    ("greedy-congested", dict(agent="tendency", tendency="greedy", scenario="dense-highway", variant="congested",
                              episodes=2, duration=20)),
    ("sac-e2e-paper", dict(agent="sac-e2e", scenario="dense-highway", variant="paper", episodes=1, duration=20)),
    ("learned-highway-fast-v0", dict(agent="tendency", scenario="highway-env:highway-fast-v0", episodes=1,
                                     duration=10)),
    ("mpc-sumo", dict(agent="mpc", scenario="dense-highway", variant="paper", simulator="sumo", episodes=1,
                      duration=10)),
    ("greedy-cut-in", dict(agent="tendency", tendency="greedy", scenario="cut-in", episodes=1, duration=15)),
]
STRESS = dict(agent="tendency", families=["hard-brake", "faults"], episodes_per_family=1, duration=10)
LOGGED = ("ego", "control", "rung", "tendency", "lane")  # the step log's arrays that are the driving
SUMMARY = ("seed", "steps", "collided", "at_fault_collision", "off_road", "completed", "end_reason",
           "mean_speed_mps", "min_distance_m")


def log_digest(path: pathlib.Path) -> str:
    with np.load(path) as log:
        digest = hashlib.sha256()
        for key in LOGGED:
            if key in log:
                digest.update(key.encode())
                digest.update(np.ascontiguousarray(log[key]).tobytes())
        return digest.hexdigest()


def fingerprint() -> dict:
    import tendency

    result: dict = {}
    for name, kwargs in RUNS:
        with tempfile.TemporaryDirectory() as tmp:
            out = pathlib.Path(tmp) / name
            run = tendency.evaluate(seed=0, out=out, **kwargs)
            logs = sorted((out / "episodes").glob("episode_*.npz"))
            result[name] = {
                "mean_speed_mps": run.mean_speed_mps, "collisions": run.collisions,
                "episodes": [{**{k: ep.get(k) for k in SUMMARY if k in ep}, "log_sha256": log_digest(log)}
                             for ep, log in zip(run.episodes, logs)]}
        print(f"{name}: {run.mean_speed_mps:.4f} m/s, {run.collisions} collisions", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        stress = tendency.stress(seed=0, out=pathlib.Path(tmp) / "stress", **STRESS)
        records = json.loads((stress.out / "episodes.json").read_text())
    records = records["episodes"] if isinstance(records, dict) else records
    result["stress"] = {"total": {k: v for k, v in stress.total.items() if k != "worst_step_ms"},
                        "episodes": [{k: r.get(k) for k in ("family", "index", "end_reason", "min_distance_m",
                                                            "mean_speed_mps", "steps", "fallbacks") if k in r}
                                     for r in records]}
    print(f"stress: {result['stress']['total']['episodes']} episodes", file=sys.stderr)
    return result


def first_difference(a, b, key: str = "") -> str | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in [*a, *(k for k in b if k not in a)]:
            found = first_difference(a.get(k), b.get(k), f"{key}.{k}" if key else str(k))
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{key}: {len(a)} entries vs {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            found = first_difference(x, y, f"{key}[{i}]")
            if found:
                return found
        return None
    same = a == b or (isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b))
    return None if same else f"{key}: {a!r} vs {b!r}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--out", type=pathlib.Path, help="write the fingerprint (JSON) here")
    group.add_argument("--compare", nargs=2, type=pathlib.Path, metavar=("A", "B"), help="compare two fingerprints")
    args = parser.parse_args(argv)
    if args.compare:
        a, b = (json.loads(p.read_text()) for p in args.compare)
        difference = first_difference(a, b)
        runs = sum(len(v["episodes"]) for v in a.values())
        if difference is None:
            print(f"identical: {len(a)} runs, {runs} episodes, every step log bit for bit")
            return 0
        print(f"different: {difference}")
        return 1
    args.out.write_text(json.dumps(fingerprint(), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

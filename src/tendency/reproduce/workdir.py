"""The reproduction directory: what may be in it, ``reproduce.yaml``, and which jobs are finished.

Layout of ``DIR``::

    reproduce.yaml        the resolved plan (preset, models, jobs), the command, versions, git revision
    models/NAME/          training_summary.json of each shipped model used (the learning figures' data)
    jobs/NAME/            one `tendency train` or `tendency evaluate` run directory per job
    comparison.json, comparison.md, figures/, videos/, report.html   redrawn from jobs/ (`tendency plot DIR`)

A job is finished when its final file is there: ``metrics.json`` (readable) of an evaluation,
``training_summary.json`` of every seed of a training run. Re-running the same reproduction skips finished
jobs; an evaluation directory without its final file is removed and redone (its episodes are deterministic
in the seed, so the numbers are those of an uninterrupted run); a training run that has its ``config.yaml``
is resumed from its checkpoints (bit-exact, ``tendency train --resume``).
"""
from __future__ import annotations

import json
import pathlib
import shutil
from typing import Any

import yaml

from tendency.config import read_yaml, write_yaml
from tendency.errors import ConfigError
from tendency.reproduce.plan import Job, Plan
from tendency.outdir import check_writable
from tendency.reproduce.plan import model_path

PLAN_FILE = "reproduce.yaml"
SUMMARY = "training_summary.json"  # tendency.learning.harness.summary.SUMMARY (not imported: it pulls in the learners)
JOBS = "jobs"
MODELS = "models"
OUTPUTS = ("comparison.json", "comparison.md", "figures", "videos", "report.html")


def job_dir(root: pathlib.Path, job: Job | str) -> pathlib.Path:
    return root / JOBS / (job if isinstance(job, str) else job.name)


def is_finished(root: pathlib.Path, job: Job) -> bool:
    out = job_dir(root, job)
    if job.kind == "train":
        return all((out / f"seed_{s}" / SUMMARY).is_file() for s in job.seeds)
    try:
        json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError):
        return False
    return True


def open_dir(root: pathlib.Path, plan: Plan, header: dict[str, Any]) -> bool:
    """Check ``root`` before anything is written; create it with ``reproduce.yaml`` if it is new.
    Returns whether an earlier run of the same reproduction is continued. Refuses (one line) a file, a
    directory with unrelated files, or one holding another reproduction."""
    check_writable(root)  # a file, a path under a file, or a place where nothing can be created
    entries = sorted(p.name for p in root.iterdir()) if root.exists() else []
    if not entries:
        root.mkdir(parents=True, exist_ok=True)
        write_yaml(root / PLAN_FILE, {**header, **plan.identity()})
        return False
    if PLAN_FILE not in entries:
        raise ConfigError(f"--out '{root}' is not empty and holds no {PLAN_FILE}: not a reproduction directory; "
                          f"choose a new directory")
    stored = read_yaml(root / PLAN_FILE, what="reproduce")
    _check_same(root, stored, plan)
    unknown = [e for e in entries if e not in (PLAN_FILE, JOBS, MODELS, *OUTPUTS)]
    names = {j.name for j in plan.jobs}
    unknown += [f"{JOBS}/{p.name}" for p in sorted((root / JOBS).iterdir())
                if p.name not in names] if (root / JOBS).is_dir() else []
    if unknown:
        raise ConfigError(f"--out '{root}' holds '{unknown[0]}', which is not part of this reproduction; "
                          f"move it away or choose a new directory")
    return True


def _check_same(root: pathlib.Path, stored: dict[str, Any], plan: Plan) -> None:
    mine = yaml.safe_load(yaml.safe_dump(plan.identity(), sort_keys=False))
    for key, value in mine.items():
        if stored.get(key) != value:
            theirs = stored.get("request") or {}
            what = ", ".join(f"{k} {theirs.get(k)}" for k in ("preset", "scenario", "variant", "seed", "retrain"))
            differs = key if key != "request" else next(
                (k for k in value if theirs.get(k) != value[k]), "request")
            raise ConfigError(f"--out '{root}' holds another reproduction ({what}; its {differs} differs); "
                              f"choose a new directory")


def keep_model_summaries(root: pathlib.Path, plan: Plan) -> None:
    """Copy each shipped model's training_summary.json to ``root/models/NAME/`` (once), so that the
    directory alone redraws its learning figures."""
    for key, entry in plan.models.items():
        kept = root / MODELS / entry["name"] / SUMMARY if entry["source"] == "shipped" else None
        if kept is not None and not kept.is_file():
            kept.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(model_path(plan, key, root) / SUMMARY, kept)


def load_plan(root: pathlib.Path) -> tuple[Plan, dict[str, Any]]:
    """The plan and header stored in ``root/reproduce.yaml`` (``tendency plot DIR``)."""
    path = root / PLAN_FILE
    if not path.is_file():
        raise ConfigError(f"'{root}' holds no {PLAN_FILE}: not a reproduction directory")
    data = read_yaml(path, what="reproduce")
    return Plan.from_identity(data), data

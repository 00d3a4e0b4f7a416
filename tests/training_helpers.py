"""Shared by the training tests: tiny training settings and readers of what a run writes."""
from __future__ import annotations

import csv
import json
import zipfile

# a few short episodes (4 s = 40 steps), updates from step 40, frequent logs and checkpoints
TINY = {"training": {"episode_duration_s": 4.0, "checkpoint_every": 80, "log_every": 20},
        "sac": {"learning_starts": 40, "batch_size": 32, "buffer_size": 1000}}


def rows(path):
    """The rows of a CSV file (progress.csv, episodes.csv) as dicts."""
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def rewrite_meta(src, dst, **changes):
    """Copy the checkpoint ``src`` to ``dst`` with ``changes`` applied to its meta.json."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            data = zin.read(name)
            if name == "meta.json":
                data = json.dumps({**json.loads(data), **changes}).encode()
            zout.writestr(name, data)

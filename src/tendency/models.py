"""The shipped models: trained policies committed under ``models/`` at the repository root, which of them
``tendency evaluate`` drives with when no ``--checkpoint`` is given, and how one is exported from a run.

A model directory ``models/NAME`` holds

- ``policy.zip``: a policy export (:mod:`tendency.learning.harness.checkpoint`): the checkpoint's ``meta.json``
  (agent, scenario, variant, lane count, feature / observation names, learning, scenario and planner
  settings, versions, seed, step, plus ``exported_from``), ``model.json`` (the SAC described: hyper-parameters,
  spaces, counters) and ``weights.pt`` (tensors and state dicts only, loaded with ``weights_only=True``); no
  replay buffer, no env state, nothing pickled;
- ``training_summary.json``: the summary of the training seed it was exported from.

``tendency export-model RUN_DIR[/seed_K] --out models/NAME`` writes both; ``--checkpoint models/NAME`` (or
its ``policy.zip``) is accepted wherever a checkpoint is. :data:`SHIPPED` is the one table of defaults.
"""
from __future__ import annotations

import dataclasses
import pathlib
import shutil

import tendency
from tendency.errors import ConfigError
from tendency.learning.harness import checkpoint as ckpt
from tendency.names import END_TO_END, TENDENCY
from tendency.learning.policy import ResolvedCheckpoint, check_policy_loads, resolve_checkpoint
from tendency.learning.harness.summary import SUMMARY
from tendency.outdir import check_out_dir
from tendency.scenarios.registry import ROAD_SCENARIOS, SCENARIOS

# (agent, scenario, variant) -> directory under models/: the policy `tendency evaluate` uses by default
SHIPPED: dict[tuple[str, str, str], str] = {
    (TENDENCY, "dense-highway", "paper"): "tendency-dense-highway-paper",
    (TENDENCY, "dense-highway", "congested"): "tendency-dense-highway-congested",
    (END_TO_END, "dense-highway", "paper"): "sac-e2e-dense-highway-paper",
    (TENDENCY, "curved-highway", "r250"): "tendency-curved-highway-r250",
}
# (agent, scenario, variant) -> the (scenario, variant) whose shipped model drives it where none is trained for
# it: recorded traffic is driven by the policy of the paper's traffic (through a 3-lane window on wider roads,
# tendency.agents.lane_window; docs/scenarios.md)
BORROWED: dict[tuple[str, str, str], tuple[str, str]] = {
    (TENDENCY, "commonroad", "default"): ("dense-highway", "paper"),
    # CommonRoad's interactive benchmark: the same recorded US-101 roads, SUMO's traffic
    (TENDENCY, "commonroad-interactive", "default"): ("dense-highway", "paper"),
    # highway-env's own environments (3 or 4 lanes of 4 m, 20-30 m/s traffic), through a lane window on 4 lanes
    (TENDENCY, "highway-env:highway-v0", "default"): ("dense-highway", "paper"),
    (TENDENCY, "highway-env:highway-fast-v0", "default"): ("dense-highway", "paper"),
    # merge-v0: its 2 main lanes and the merge lane beside them, 3 lanes as the network was trained on
    (TENDENCY, "highway-env:merge-v0", "default"): ("dense-highway", "paper"),
    # roads that curve, merge or drop a lane, with the paper's traffic (through a lane window on the on-ramp's 4)
    **{(TENDENCY, name, variant): ("dense-highway", "paper")
       for name in ROAD_SCENARIOS for variant in SCENARIOS[name].variants if (TENDENCY, name, variant) not in SHIPPED},
}
MODELS = "models"  # the directory at the repository root


def models_dir() -> pathlib.Path:
    """``models/`` of the source repository the package runs from (``REPO/src/tendency`` -> ``REPO/models``)."""
    package = pathlib.Path(tendency.__file__).resolve().parent
    for root in package.parents:
        if (root / "pyproject.toml").is_file() and (root / "src" / package.name).resolve() == package:
            return root / MODELS
    raise ConfigError(f"shipped models: the tendency package in '{package.parent}' is not in its source "
                      f"repository, so there is no {MODELS}/ directory; pass --checkpoint")


def shipped_model(agent: str, scenario: str, variant: str) -> pathlib.Path | None:
    """The directory of the shipped model for ``agent`` on ``scenario``/``variant``; None if the table has none.
    A table entry whose directory is missing is a one-line ConfigError."""
    name = SHIPPED.get((agent, scenario, variant))
    if name is None and (agent, scenario, variant) in BORROWED:
        name = SHIPPED.get((agent, *BORROWED[(agent, scenario, variant)]))
    if name is None:
        return None
    path = models_dir() / name
    if not (path / ckpt.POLICY_FILENAME).is_file():
        raise ConfigError(f"shipped model '{name}' (the default of --agent {agent} on {scenario}, variant "
                          f"{variant}) is missing: no {ckpt.POLICY_FILENAME} in '{path}'; pass --checkpoint")
    return path


def resolve_shipped(agent: str, scenario: str, variant: str) -> ResolvedCheckpoint | None:
    """:func:`shipped_model`, resolved like ``--checkpoint`` and recorded as the default it is."""
    path = shipped_model(agent, scenario, variant)
    if path is None:
        return None
    resolved = resolve_checkpoint(path)
    return dataclasses.replace(resolved, selection=f"shipped model '{path.name}' (default for {scenario}, {variant})")


def export_model(source: pathlib.Path, out: pathlib.Path) -> ResolvedCheckpoint:
    """Write the policy export of ``source`` (a run directory: its best seed; a seed directory; a checkpoint)
    to the new directory ``out``: ``policy.zip`` and the seed's ``training_summary.json``.

    Everything is checked before ``out`` is created: ``out`` is new or empty, the checkpoint resolves, its
    seed finished training (a summary exists), and its policy loads against the scenario it records.
    """
    check_out_dir(out)
    resolved = resolve_checkpoint(source, flag="RUN_DIR")
    summary = resolved.path.parent / SUMMARY
    if not summary.is_file():
        raise ConfigError(f"RUN_DIR: no {SUMMARY} beside '{resolved.path}' (the seed has not finished "
                          f"training; finish it with `tendency train --resume`)")
    check_policy_loads(resolved)
    meta = {k: v for k, v in resolved.meta.items() if k not in ("format", "version")}
    meta["exported_from"] = {"checkpoint": str(resolved.path), "selection": resolved.selection}
    out.mkdir(parents=True, exist_ok=True)
    ckpt.write_policy(out / ckpt.POLICY_FILENAME, meta=meta, model=ckpt.read_model(resolved.path))
    shutil.copyfile(summary, out / SUMMARY)
    return resolved

"""Shipped configs and models that match the code: each config's and model's feature names against an explicit
list, the paper's Eq. 17 as a config (continuous weights over every lane's Algorithm-1 target), and the shipped
models' recorded planner settings against today's defaults and the known differences of ``models/README.md``."""
from __future__ import annotations

import dataclasses
import json
import pathlib
import re
import subprocess
import zipfile

import numpy as np
import pytest
import yaml

from tendency.agents.planner_agents import TendencyAgent, lane_goals
from tendency.learning.config import learning_config_from, read_training_file
from tendency.learning.features import feature_names
from tendency.planning.config import SAFETY_ENVELOPE, PlannerConfig
from tendency.resolve import read_config_sections, resolve_configs

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
MODELS = ROOT / "models"

PAPER_STATE = ("D_0", "L_0", "D_1", "L_1", "D_2", "L_2")  # s^eps = [D_1, L_1, ..., D_m, L_m], m = 3
FULL_STATE = PAPER_STATE + ("V_0", "V_1", "V_2", "ego_speed", "P_0", "P_1", "P_2")  # the default features

# every shipped config with a features: section, and the state it gives on the 3-lane road
OUTCOME_STATE = FULL_STATE + tuple(f"{k}_{j}" for k in ("P16s", "R", "W", "F") for j in range(3))
EXPECTED_CONFIG_FEATURES = {"paper_faithful_learner.yaml": PAPER_STATE, "outcome_learner.yaml": OUTCOME_STATE,
                            "hindsight_learner.yaml": OUTCOME_STATE,
                            "residual_learner.yaml": OUTCOME_STATE + ("rule_tendency",)}
EXPECTED_MODEL_FEATURES = {
    "tendency-dense-highway-paper": FULL_STATE,
    "tendency-dense-highway-congested": FULL_STATE,
    "tendency-curved-highway-r250": FULL_STATE,
    "sac-e2e-dense-highway-paper": None,  # its observation is the end-to-end one (checked in tests/test_models.py)
}


def _meta(model: str) -> dict:
    with zipfile.ZipFile(MODELS / model / "policy.zip") as z:
        return json.loads(z.read("meta.json"))


def _model_names() -> list[str]:
    return sorted(p.parent.name for p in MODELS.glob("*/policy.zip"))


# --- feature names --------------------------------------------------------------------------------
def test_configs__feature_names_are_the_expected_ones():
    with_features = sorted(p.name for p in CONFIGS.glob("*.yaml") if "features" in (yaml.safe_load(p.read_text()) or {}))
    assert with_features == sorted(EXPECTED_CONFIG_FEATURES)
    for name in with_features:
        sections = read_training_file(CONFIGS / name)
        features = learning_config_from({k: v for k, v in sections.items() if k in ("features", "reward")}).features
        assert feature_names(3, features) == EXPECTED_CONFIG_FEATURES[name], name


def test_shipped_models__feature_names_are_the_expected_ones():
    assert _model_names() == sorted(EXPECTED_MODEL_FEATURES)
    for model, expected in EXPECTED_MODEL_FEATURES.items():
        meta = _meta(model)
        if expected is None:
            assert meta["agent"] == "sac-e2e"
            continue
        assert tuple(meta["feature_names"]) == expected, model
        features = learning_config_from({"features": meta["features"]}).features
        assert feature_names(meta["n_lanes"], features) == expected, model  # what this code produces from them


# --- Eq. 17 literally -----------------------------------------------------------------------------
def test_paper_eq17_config__interaction_targets_with_continuous_weights(planner):
    from conftest import make_scene

    sections = read_config_sections(CONFIGS / "paper_eq17.yaml")
    cfg = resolve_configs("dense-highway", "paper", sections=sections).planner_config
    default = resolve_configs("dense-highway", "paper").planner_config
    assert cfg.lane_goal == "interaction" and cfg.weights.lane_commitment == 0.0
    # everything else is the default planner
    assert dataclasses.replace(cfg, lane_goal=default.lane_goal,
                               weights=dataclasses.replace(cfg.weights, lane_commitment=default.weights.lane_commitment)
                               ) == default
    scene = make_scene([0.0, 3.5, 0.0, 10.0], [[40.0, 3.5, 0.0, 8.0], [60.0, 7.0, 0.0, 9.0]])  # ego in lane 1 of 3
    agent = TendencyAgent(0.5, cfg)
    decision = agent.act(scene)
    w = decision.plan.lane_weights
    assert w[1] == pytest.approx(w[2]) and w[1] > 0.45 and w[0] < 1e-3  # c(0.5) = 1.5: between lanes 1 and 2
    impact = agent.planner.select(scene)
    idm_terminal = agent.planner.lane_targets(scene, impact).target
    np.testing.assert_allclose(decision.plan.targets, idm_terminal)  # Algorithm 1's terminal poses, every lane
    np.testing.assert_allclose(lane_goals(scene, agent.planner.lane_targets(scene, impact), cfg), idm_terminal)
    # the default commits to one lane instead
    committed = TendencyAgent(0.5, default).act(scene).plan.lane_weights
    assert committed[1] > 0.99


# --- recorded planner settings against today's defaults -------------------------------------------
ABSENT = "absent"


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _known_differences() -> dict[str, dict[str, tuple]]:
    """models/README.md's table: model -> setting -> (recorded, today); every row must say why."""
    text = (MODELS / "README.md").read_text()
    section = text.split("## Known differences from today's planner defaults", 1)[1]
    rows: dict[str, dict[str, tuple]] = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 5 or not cells[0].startswith("`"):
            continue
        model, setting, recorded, today = (re.fullmatch(r"`(.*)`", c).group(1) for c in cells[:4])
        assert cells[4], f"{model} {setting}: no reason given"
        assert setting.split(".")[0] not in SAFETY_ENVELOPE, f"{setting}: the safety envelope never applies from a model"
        rows.setdefault(model, {})[setting] = (recorded if recorded == ABSENT else yaml.safe_load(recorded),
                                               yaml.safe_load(today))
    return rows


def _actual_differences(model: str, defaults: PlannerConfig | None = None) -> dict[str, tuple]:
    recorded = _flat(_meta(model)["planner_config"])
    today = _flat(json.loads(json.dumps(dataclasses.asdict(defaults or PlannerConfig()))))
    out = {}
    for key in sorted(set(recorded) | set(today)):
        if key.split(".")[0] in SAFETY_ENVELOPE:
            continue
        rec, now = recorded.get(key, ABSENT), today.get(key, ABSENT)
        if rec != now:
            out[key] = (rec, now)
    return out


def test_shipped_models__recorded_planner_settings_differ_only_as_models_readme_lists():
    known = _known_differences()
    assert set(known) <= set(_model_names())
    for model in _model_names():  # a model the table does not name was trained with today's defaults
        assert _actual_differences(model) == known.get(model, {}), (
            f"{model}: update the table in models/README.md (or the defaults) deliberately")


def test_provenance_check__catches_a_silent_default_change_but_not_the_safety_envelope():
    model = "tendency-dense-highway-paper"
    changed = dataclasses.replace(PlannerConfig(), horizon=31, lead_brake_decel=7.0)
    diff = _actual_differences(model, changed)
    assert diff["horizon"] == (30, 31) and "lead_brake_decel" not in diff


# --- where each model came from ---------------------------------------------------------------------
# models whose training revision is not a commit of this repository (models/README.md, "Provenance"): each is
# replaced by a model trained here, and its entry removed, when one is
TRAINED_OUTSIDE_THIS_HISTORY: dict[str, str] = {}


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=30)


def test_shipped_models__were_trained_by_a_clean_tree_of_this_repositorys_history():
    try:
        shallow = _git("rev-parse", "--is-shallow-repository")
    except (OSError, subprocess.SubprocessError):
        pytest.skip("no git")
    if shallow.returncode != 0 or shallow.stdout.strip() != "false":
        pytest.skip("not a full git checkout: the training revisions cannot be looked up")
    for model in _model_names():
        revision = _meta(model)["versions"]["git"]
        if model in TRAINED_OUTSIDE_THIS_HISTORY:
            assert revision == TRAINED_OUTSIDE_THIS_HISTORY[model], model
            continue
        assert revision and not revision.endswith("+dirty"), (model, revision)
        assert _git("cat-file", "-e", f"{revision}^{{commit}}").returncode == 0, (model, revision)

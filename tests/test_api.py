"""The Python API (tendency.api): the import line, the same numbers as the command line, the agents used
directly, a caller's own highway-env env, the examples."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import gymnasium
import numpy as np
import pytest

from conftest import REPO
from tendency.cli import main
from tendency.errors import ConfigError


def test_public_names_import():
    from tendency import MpcAgent, TendencyAgent, evaluate, make_env, reproduce, stress, train  # noqa: F401
    import tendency
    from tendency.agents import TendencyAgent as PlannerTendencyAgent

    # the public TendencyAgent is the planner agent plus its constructor from a model
    assert issubclass(TendencyAgent, PlannerTendencyAgent) and hasattr(TendencyAgent, "from_model")

    for name in ("make_env", "MpcAgent", "TendencyAgent", "evaluate", "train", "stress", "reproduce", "drive",
                 "EvaluationResult"):
        assert name in dir(tendency)
    with pytest.raises(AttributeError):
        tendency.no_such_name  # noqa: B018


def test_stress_and_reproduce_stay_the_functions_after_their_subpackages_load():
    import tendency.reproduce.plan  # noqa: F401
    import tendency.stress.suite  # noqa: F401
    from tendency import reproduce, stress
    from tendency.stress import families

    assert callable(stress) and stress.__module__ == "tendency.api"
    assert callable(reproduce) and reproduce.__module__ == "tendency.api"
    assert callable(families)


def test_public_entries_document_every_parameter():
    import inspect

    from tendency import TendencyAgent, api

    for fn in (api.make_env, api.planner_config, api.evaluate, api.train, api.resume_training, api.stress,
               api.resume_stress, api.falsify, api.evolve, api.reproduce, api.drive,
               api.load_tendency_model, TendencyAgent.from_model, TendencyAgent.__init__):
        doc = inspect.getdoc(fn) or ""
        for name in inspect.signature(fn).parameters:
            if name not in ("self", "cls"):
                assert f":param {name}:" in doc, (fn.__qualname__, name)
        assert fn is TendencyAgent.__init__ or ":return:" in doc, fn.__qualname__


def test_evaluate_by_name_equals_the_cli_and_an_agent_object(tmp_path):
    from tendency import MpcAgent, evaluate
    from tendency.api import EvaluationResult, planner_config

    result = evaluate("mpc", scenario="dense-highway", episodes=1, duration=2, seed=0)
    assert isinstance(result, EvaluationResult) and result.out is None
    assert 5.0 < result.mean_speed_mps < 15.0 and result.collisions == 0 and result.completion_rate == 1.0
    assert result.min_distance_m > 0 and math.isclose(sum(result.rung_share.values()), 1.0)
    assert len(result.episodes) == 1 and result.episodes[0]["steps"] == 20
    with pytest.raises(AttributeError):
        result.collisions = 1  # frozen

    assert main(["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "1", "--duration", "2",
                 "--seed", "0", "--out", str(tmp_path / "cli")]) == 0
    cli = json.loads((tmp_path / "cli" / "metrics.json").read_text())
    assert cli["mean_speed_mps"] == result.mean_speed_mps and cli["min_distance_m"] == result.min_distance_m

    # an agent object built with the scenario's planner settings drives the same episode
    kept = evaluate(MpcAgent(planner_config("dense-highway")), episodes=1, duration=2, seed=0, out=tmp_path / "api")
    assert kept.mean_speed_mps == result.mean_speed_mps and kept.out == tmp_path / "api"
    assert json.loads((tmp_path / "api" / "metrics.json").read_text())["mean_speed_mps"] == kept.mean_speed_mps


def test_bad_input_is_one_line_and_writes_nothing(tmp_path):
    from tendency import evaluate, reproduce, stress

    out = tmp_path / "run"
    for call, text in ((lambda: evaluate("bus", out=out), "agent: unknown agent 'bus'"),
                       (lambda: evaluate("mpc", episodes=0, out=out), "episodes:"),
                       (lambda: evaluate("mpc", seed=-1, out=out), "seed:"),
                       (lambda: evaluate("mpc", "dense-highway", "foggy", out=out), "--variant: unknown variant"),
                       (lambda: evaluate("mpc", tendency=0.5, out=out), "tendency: only applies"),
                       (lambda: stress("mpc", ["nope"], out=out), "unknown family 'nope'"),
                       (lambda: reproduce("nope", out=out), "preset")):
        with pytest.raises(ConfigError, match=text) as err:
            call()
        assert "\n" not in str(err.value)
    assert not out.exists()


def test_agents_act_directly_on_a_scene():
    from tendency import TendencyAgent, make_env
    from tendency.api import planner_config

    env = make_env("dense-highway", "paper", seed=0)
    scene = env.unwrapped.scene
    planner = planner_config("dense-highway", "paper")
    for agent in (TendencyAgent(tendency=0.5), TendencyAgent("greedy", planner)):
        decision = agent.act(scene)
        assert decision.control.shape == (2,) and np.isfinite(decision.control).all()
        assert -1.0 <= decision.tendency <= 1.0
    env.step(decision.control)
    with pytest.raises(ConfigError, match="tendency: must be a number"):
        TendencyAgent("fast")
    env.close()


def test_from_model_loads_the_shipped_model():
    from tendency import TendencyAgent, make_env
    from tendency.learning.policy import LearnedTendency

    agent = TendencyAgent.from_model("tendency-dense-highway-paper")
    assert isinstance(agent, TendencyAgent) and isinstance(agent.tendency_source, LearnedTendency)
    assert agent.planner.config.desired_speed == pytest.approx(make_env("dense-highway", "paper").config
                                                               .ego_desired_speed)
    env = make_env("dense-highway", "paper", seed=3)
    decision = agent.act(env.unwrapped.scene)
    assert np.isfinite(decision.control).all() and -1.0 <= decision.tendency <= 1.0
    by_path = TendencyAgent.from_model(REPO / "models" / "tendency-dense-highway-paper" / "policy.zip")
    assert by_path.act(env.unwrapped.scene).tendency == decision.tendency
    with pytest.raises(ConfigError, match="model: no file or shipped model 'nope'"):
        TendencyAgent.from_model("nope")
    with pytest.raises(ConfigError, match="not a tendency network"):
        TendencyAgent.from_model("sac-e2e-dense-highway-paper")
    env.close()


def test_drive_a_callers_highway_env_env():
    import highway_env  # noqa: F401

    from tendency import drive

    env = gymnasium.make("highway-fast-v0", config={"vehicles_count": 15})
    own = dict(env.unwrapped.config)
    steps = []
    result = drive(env, "mpc", episodes=1, seed=0, duration=2.0, on_step=lambda scene, d: steps.append(d.control))
    assert len(steps) == result.episodes[0]["steps"] == 20 and np.isfinite(np.array(steps)).all()
    assert result.collisions == 0 and result.mean_speed_mps > 15.0
    assert "return" in result.episodes[0]["highway_env"]
    assert env.unwrapped.config["action"] == own["action"]  # the env's own settings are back
    assert env.unwrapped.config["vehicles_count"] == 15
    again = drive(env, "mpc", episodes=1, seed=0, duration=2.0)  # same seed, same episode
    assert again.mean_speed_mps == result.mean_speed_mps
    with pytest.raises(ConfigError, match="env: 'CartPole-v1' is not a straight-road|env: a highway-env"):
        drive(gymnasium.make("CartPole-v1"), "mpc")
    env.close()


def test_stress_returns_stress_json(tmp_path):
    from tendency import stress

    result = stress("mpc", "hard-brake", episodes_per_family=1, seed=0, duration=10.0, out=tmp_path / "s")
    assert result.total["episodes"] == 1 and result.total["unhandled_failures"] == 0
    assert list(result.families) == ["hard-brake"]
    assert json.loads((tmp_path / "s" / "stress.json").read_text()) == json.loads(json.dumps(result.stress))


def _example(name: str, *args: str, timeout: float = 120) -> str:
    env = {**os.environ, "TENDENCY_EXAMPLE_FAST": "1", "PYTHONPATH": str(REPO / "src")}
    done = subprocess.run([sys.executable, str(REPO / "examples" / name), *args], env=env, capture_output=True,
                          text=True, timeout=timeout)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_example_drive_scenario():
    out = _example("drive_scenario.py")
    assert "mpc:" in out and "tendency:" in out and "0 collisions" in out


def test_example_own_env():
    assert "mpc on highway-fast-v0" in _example("own_env.py")


def test_example_train(tmp_path):
    out = _example("train_2000_steps.py", str(tmp_path / "run"))
    assert "trained 300 steps" in out and "learned tendency" in out
    assert (tmp_path / "run" / "seed_0" / "training_summary.json").is_file()


def test_the_readme_api_snippet_runs(tmp_path):
    """The README's "Python API at a glance" block, as a user would paste it (in a fresh directory)."""
    import re

    readme = (REPO / "README.md").read_text()
    section = readme[readme.index("Python API at a glance"):]
    code = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    assert "evaluate(" in code and "from_model(" in code and "train(" in code and "drive(" in code
    env = dict(os.environ, SDL_VIDEODRIVER="dummy")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=env,
                         timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    speed, collisions, completion = out.stdout.split()[:3]
    assert 5.0 < float(speed) < 15.0 and int(collisions) == 0 and float(completion) == 1.0
    assert (tmp_path / "runs" / "t" / "config.yaml").is_file()

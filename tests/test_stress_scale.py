"""tendency stress at scale: exact rate bounds, runs that continue, and a real two-node Ray cluster."""
from __future__ import annotations

import json
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest

from tendency.errors import ConfigError
from tendency.stress import families
from tendency.stress import suite
from tendency.stress.runner import AgentChoice, clopper_pearson_upper, strip_timing, summarise

SRC = pathlib.Path(__file__).resolve().parents[1] / "src"
SHORT = dict(episodes_per_family=1, seed=2, duration_s=2.0, fault_rate=0.1)  # 20 steps an episode
FAMS = ["hard-brake", "faults"]


# ------------------------------------------------------------------------------------------------ bounds
def test_clopper_pearson__known_values_one_sided():
    from scipy.stats import binom

    assert clopper_pearson_upper(0, 3000) == pytest.approx(0.000998, abs=5e-7)
    assert clopper_pearson_upper(0, 300) == pytest.approx(0.00994, abs=5e-6)
    assert clopper_pearson_upper(0, 300) == pytest.approx(1 - 0.05 ** (1 / 300), rel=1e-12)
    for k, n in ((1, 300), (3, 3000), (5, 10)):
        # the defining property: at the bound, k or fewer events have probability 5 %
        assert binom.cdf(k, n, clopper_pearson_upper(k, n)) == pytest.approx(0.05, rel=1e-6)
    assert clopper_pearson_upper(1, 300) == pytest.approx(0.01573, abs=5e-5)
    assert clopper_pearson_upper(4, 4) == 1.0 and clopper_pearson_upper(0, 0) is None
    with pytest.raises(ValueError):
        clopper_pearson_upper(5, 4)


def test_summarise__bounds_per_set_of_episodes():
    base = {"collided": False, "at_fault_collision": False, "off_road": False, "completed": True, "steps": 10,
            "mean_speed_mps": 10.0, "min_distance_m": 2.0, "fallbacks": {"retry": 0, "relaxed": 0, "emergency": 0},
            "worst_step_ms": 5.0, "failed_attempts": 0, "injected_faults": {"failure": 0, "nan": 0, "exception": 0},
            "unhandled_failures": 0}
    hit = {**base, "collided": True}  # a collision not at fault
    s = summarise([base] * 299 + [hit])
    assert s["at_fault_rate_upper_95"] == pytest.approx(0.00994, abs=5e-6)
    assert s["collision_rate_upper_95"] == pytest.approx(clopper_pearson_upper(1, 300))
    assert summarise([])["at_fault_rate_upper_95"] is None


# ------------------------------------------------------------------------------------------------ continuing a run
@pytest.fixture
def short_episodes(monkeypatch):
    """The suite's request check allows 2 s episodes (the suite itself asks for >= 10 s, room for every event)."""
    monkeypatch.setattr(suite, "check_request", lambda *args: None)


def _run(out, **overrides):
    kwargs = {**SHORT, **overrides}
    fams = families(kwargs.pop("families", FAMS))
    return suite.run_stress(AgentChoice("mpc"), fams, out=out, jobs=1, **kwargs)


def _episodes(out):
    records = json.loads((out / "episodes.json").read_text())
    return [{k: v for k, v in r.items() if k != "worst_step_ms"} for r in records]


def test_resume__only_missing_episodes_are_driven_and_the_summary_is_the_same(tmp_path, short_episodes, monkeypatch):
    out = tmp_path / "run"
    first = _run(out)
    assert first["total"]["episodes"] == 2 and first["total"]["at_fault_rate_upper_95"] is not None
    assert sorted(p.name for p in (out / "records").iterdir()) == ["faults_000.json", "hard-brake_000.json"]
    driven = []
    real = suite.run_stress_episode
    monkeypatch.setattr(suite, "run_stress_episode",
                        lambda task: driven.append((task.family, task.index)) or real(task))
    before = _episodes(out)
    (out / "records" / "faults_000.json").unlink()  # as if the run had stopped before this episode finished
    again = _run(out)  # the same command on the same directory continues it
    assert driven == [("faults", 0)]
    assert strip_timing(again) == strip_timing(first) and _episodes(out) == before
    assert json.loads((out / "run.json").read_text())["reused"] == 1
    driven.clear()
    grown = _run(out, episodes_per_family=2)  # a run grows in chunks
    assert sorted(driven) == [("faults", 1), ("hard-brake", 1)] and grown["total"]["episodes"] == 4
    driven.clear()
    assert strip_timing(_run(out, episodes_per_family=2)) == strip_timing(grown) and driven == []


def test_resume__other_settings_are_refused_and_nothing_changes(tmp_path, short_episodes):
    out = tmp_path / "run"
    _run(out, families=["hard-brake"])
    files = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ConfigError, match=r"^--out '.*' holds a stress run with other settings "
                                          r"\(seed: 2 there, 3 now\)"):
        _run(out, families=["hard-brake"], seed=3)
    with pytest.raises(ConfigError, match=r"\(fault_rate: 0.1 there, 0.2 now\)"):
        _run(out, families=["hard-brake"], fault_rate=0.2)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == files


def test_resume_cli__own_settings_only_one_line_errors(tmp_path, capsys):
    from tendency.cli import main

    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x").write_text("")
    cases = [(["--resume", str(tmp_path), "--seed", "1"],
              "--resume: continues with the run's own settings; drop --seed"),
             (["--resume", str(tmp_path / "other")], "--resume: '"),
             (["--seed", "1", "--episodes-per-family", "1", "--out", str(tmp_path / "new")],
              "--agent: required (or --resume DIR)"),
             (["--agent", "mpc", "--seed", "1", "--episodes-per-family", "1", "--out", str(tmp_path / "other")],
              "already exists and is not empty")]
    for argv, message in cases:
        assert main(["stress", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "new").exists()


def test_resume_cli__continues_with_the_runs_own_settings(tmp_path, short_episodes, monkeypatch, capsys):
    from tendency.cli import main

    out = tmp_path / "run"
    first = _run(out, families=["hard-brake"])
    (out / "records" / "hard-brake_000.json").unlink()
    assert main(["stress", "--resume", str(out), "--jobs", "1"]) == 0
    assert strip_timing(json.loads((out / "stress.json").read_text())) == strip_timing(first)
    assert json.loads((out / "run.json").read_text())["driven"] == 1


# ------------------------------------------------------------------------------------------------ a real cluster
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_cluster():
    """A head and one worker node of one CPU each on this machine (loopback), with their own token and temp
    directory, torn down (process groups killed) afterwards; yields (address, environment for a driver)."""
    ray_cli = shutil.which("ray", path=str(pathlib.Path(sys.executable).parent)) or shutil.which("ray")
    if ray_cli is None:
        pytest.skip("the ray CLI is not installed")
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="rt", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    token = tmp / "token"
    token.write_text(os.urandom(32).hex())
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RAY_ADDRESS")}  # workers must not
    env.update(RAY_AUTH_TOKEN_PATH=str(token), RAY_USAGE_STATS_ENABLED="0")  # find the checkout on their own
    port = _free_port()
    node = ["--num-cpus", "1", "--node-ip-address", "127.0.0.1", "--disable-usage-stats", "--block"]
    procs = []
    try:
        with (tmp / "head.log").open("w") as log:
            procs.append(subprocess.Popen([ray_cli, "start", "--head", "--port", str(port), "--include-dashboard=false",
                                           "--ray-client-server-port", str(_free_port()),
                                           "--temp-dir", str(tmp / "ray"), *node], env=env, stdout=log,
                                          stderr=subprocess.STDOUT, start_new_session=True))
        deadline = time.monotonic() + 60
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                if time.monotonic() > deadline or procs[0].poll() is not None:
                    pytest.fail(f"the Ray head did not start: {(tmp / 'head.log').read_text()[-2000:]}")
                time.sleep(0.3)
        with (tmp / "node.log").open("w") as log:
            procs.append(subprocess.Popen([ray_cli, "start", "--address", f"127.0.0.1:{port}", *node], env=env,
                                          stdout=log, stderr=subprocess.STDOUT, start_new_session=True))
        yield f"127.0.0.1:{port}", env
    finally:
        for proc in reversed(procs):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(timeout=30)
        shutil.rmtree(tmp, ignore_errors=True)


_DRIVER = """
import json, pathlib, sys, time
import ray
from tendency.fanout import map_tasks
from tendency.stress import families, suite
from tendency.stress.runner import AgentChoice

address, out = sys.argv[1], pathlib.Path(sys.argv[2])
ray.init(address=address, log_to_driver=False)  # wait for the second node, then leave: the run joins on its own
deadline = time.monotonic() + 60
while sum(n["Alive"] for n in ray.nodes()) < 2 and time.monotonic() < deadline:
    time.sleep(0.2)
ray.shutdown()
suite.check_request = lambda *args: None  # 2 s episodes
suite.run_stress(AgentChoice("mpc"), families(%(fams)r), out=out, address=address, **%(short)r)

def where(k):
    import time, ray, tendency
    time.sleep(1.0)
    return tendency.__file__, ray.get_runtime_context().get_node_id()

print(json.dumps(map_tasks(where, [0, 1], address=address)))
"""


def test_cluster__a_two_node_cluster_gives_the_serial_stress_json(tmp_path, ray_cluster, short_episodes):
    address, env = ray_cluster
    driver = tmp_path / "driver.py"
    driver.write_text(_DRIVER % {"fams": FAMS, "short": SHORT})
    run = subprocess.run([sys.executable, str(driver), address, str(tmp_path / "cluster")], capture_output=True,
                         text=True, timeout=300, env={**env, "PYTHONPATH": str(SRC)})
    assert run.returncode == 0, run.stderr[-3000:]
    where = json.loads(run.stdout.strip().splitlines()[-1])
    # the workers imported this checkout (their nodes' Python alone would find another install), on both nodes
    assert {pathlib.Path(f).resolve().parent.parent for f, _ in where} == {SRC}
    assert len({node for _, node in where}) == 2
    serial = _run(tmp_path / "serial")
    cluster = json.loads((tmp_path / "cluster" / "stress.json").read_text())
    assert strip_timing(cluster) == strip_timing(serial)
    assert _episodes(tmp_path / "cluster") == _episodes(tmp_path / "serial")
    assert json.loads((tmp_path / "cluster" / "run.json").read_text())["ray_address"] == address

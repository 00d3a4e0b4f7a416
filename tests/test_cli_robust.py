"""The commands' rough edges: an unusable --out is one line before any work, `plot` does not overwrite figures
silently, and an interrupted `tendency evaluate` is continued by the same command."""
from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
import yaml

from tendency.cli import main
from tendency.errors import ConfigError
from tendency.evaluation import runner
from tendency.episodes import EpisodeLog
from tendency.evaluation.rollout import run_episode
from tendency.outdir import check_writable

EVALUATE = ["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--duration", "2", "--seed", "0"]
TIMINGS = ("wall_time_s",)  # the only entries of metrics.json that differ between identical runs, with ...
PLANNER_TIMINGS = ("median_ms", "p95_ms", "p99_ms", "max_ms")  # ... the solve times of the driven steps


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


def _snapshot(root: pathlib.Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _without_timings(metrics: dict) -> dict:
    m = {k: v for k, v in metrics.items() if k not in TIMINGS}
    m["planner"] = {k: v for k, v in m["planner"].items() if k not in PLANNER_TIMINGS}
    return m


# --- an unusable --out ------------------------------------------------------------------------------
def _command(name: str, out: pathlib.Path, run: pathlib.Path) -> list[str]:
    return {
        "evaluate": [*EVALUATE, "--episodes", "1", "--out", str(out)],
        "stress": ["stress", "--agent", "mpc", "--episodes-per-family", "1", "--seed", "0", "--jobs", "1",
                   "--out", str(out)],
        "export-model": ["export-model", str(run), "--out", str(out)],
        "train": ["train", "--scenario", "dense-highway", "--steps", "10", "--out", str(out)],
        "reproduce": ["reproduce", "--out", str(out)],
        "plot": ["plot", str(run), "--out", str(out)],
    }[name]


@pytest.fixture
def fake_run(tmp_path) -> pathlib.Path:
    """Enough of a run directory for `plot` to get to its --out check (one episode log's name)."""
    run = tmp_path / "run"
    (run / "episodes").mkdir(parents=True)
    (run / "episodes" / "episode_000.npz").write_bytes(b"")
    return run


@pytest.mark.parametrize("command", ["evaluate", "stress", "export-model", "train", "reproduce", "plot"])
@pytest.mark.parametrize("where", ["an existing file", "under a file"])
def test_out__a_file_or_a_path_under_one_is_one_line_exit_2(tmp_path, fake_run, capsys, command, where):
    blocker = tmp_path / "notes.txt"
    blocker.write_text("keep")
    out = blocker if where == "an existing file" else blocker / "sub" / "out"
    before = _snapshot(tmp_path)
    assert main(_command(command, out, fake_run)) == 2
    err = _one_line_error(capsys)
    assert f"--out '{out}'" in err and "is a file, not a directory" in err, err
    assert _snapshot(tmp_path) == before  # nothing written, nothing touched


def _unwritable_dir() -> pathlib.Path | None:
    """A directory where this process cannot create anything, whoever it runs as (sysfs refuses even root)."""
    sys_dir = pathlib.Path("/sys")
    try:
        check_writable(sys_dir / "tendency-check")
    except ConfigError:
        return sys_dir if sys_dir.is_dir() else None
    return None


@pytest.mark.skipif(_unwritable_dir() is None, reason="no directory here refuses new files")
@pytest.mark.parametrize("command", ["evaluate", "export-model", "plot"])
def test_out__an_unwritable_place_is_one_line_exit_2(fake_run, capsys, command):
    out = _unwritable_dir() / "tendency-run"
    assert main(_command(command, out, fake_run)) == 2
    err = _one_line_error(capsys)
    assert f"--out '{out}': cannot create files in '{out.parent}'" in err, err
    assert not out.exists()


def test_check_writable__leaves_nothing_behind(tmp_path):
    check_writable(tmp_path / "a" / "b")
    check_writable(tmp_path)
    assert list(tmp_path.iterdir()) == []


# --- plot --out -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def one_episode_run(tmp_path_factory) -> pathlib.Path:
    run = tmp_path_factory.mktemp("plot") / "run"
    assert main([*EVALUATE, "--episodes", "1", "--duration", "1", "--out", str(run)]) == 0
    return run


def test_plot__refuses_to_overwrite_figures_without_force(one_episode_run, tmp_path, capsys):
    figures = tmp_path / "figs"
    assert main(["plot", str(one_episode_run), "--out", str(figures)]) == 0
    assert "wrote 4 figures to" in capsys.readouterr().err
    (figures / "mine.txt").write_text("mine")
    before = _snapshot(figures)
    assert main(["plot", str(one_episode_run), "--out", str(figures)]) == 2
    err = _one_line_error(capsys)
    assert "already holds 4 of the 4 figures" in err and "--force" in err
    assert _snapshot(figures) == before
    assert main(["plot", str(one_episode_run), "--out", str(figures), "--force"]) == 0
    err = capsys.readouterr().err
    assert "wrote 4 figures" in err and "replacing 4 that were there" in err
    assert (figures / "mine.txt").read_text() == "mine" and len(list(figures.glob("*.png"))) == 4


def test_plot__out_naming_a_figure_file_is_one_line_exit_2(one_episode_run, tmp_path, capsys):
    assert main(["plot", str(one_episode_run), "--out", str(tmp_path / "figure.png")]) == 2
    assert "names a figure file" in _one_line_error(capsys)
    assert not (tmp_path / "figure.png").exists()


# --- episode logs -----------------------------------------------------------------------------------
def test_episode_log__load_gives_back_what_was_saved(one_episode_run, tmp_path):
    path = one_episode_run / "episodes" / "episode_000.npz"
    log = EpisodeLog.load(path)
    assert log.steps == 10 and log.n_lanes == 3
    log.save(tmp_path, 0)
    again = EpisodeLog.load(tmp_path / "episode_000.npz")
    assert again.summary() == log.summary()
    saved_csv = (one_episode_run / "episodes" / "episode_000.csv").read_bytes()
    assert (tmp_path / "episode_000.csv").read_bytes() == saved_csv
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode_000.csv", "episode_000.npz"]  # no temporaries
    assert np.array_equal(np.array(again.ego), np.array(log.ego))


# --- resuming an evaluation -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def full_run(tmp_path_factory) -> pathlib.Path:
    """Three uninterrupted episodes: what a continued run must end up with."""
    out = tmp_path_factory.mktemp("full") / "run"
    assert main([*EVALUATE, "--episodes", "3", "--out", str(out)]) == 0
    return out


class _Driven:
    """Counts the episodes run_episode drives; ``interrupt_at``: the call that raises KeyboardInterrupt (Ctrl-C)."""

    def __init__(self, interrupt_at: int | None = None):
        self.seeds: list[int] = []
        self.interrupt_at = interrupt_at

    def __call__(self, env, agent, seed, **kwargs):
        if len(self.seeds) == self.interrupt_at:
            raise KeyboardInterrupt
        self.seeds.append(seed)
        return run_episode(env, agent, seed, **kwargs)


def test_evaluate__interrupted_run_is_continued_by_the_same_command(full_run, tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    args = [*EVALUATE, "--episodes", "3", "--out", str(out)]
    seeds = yaml.safe_load((full_run / "config.yaml").read_text())["episode_seeds"]
    first = _Driven(interrupt_at=2)  # Ctrl-C during the third episode
    monkeypatch.setattr(runner, "run_episode", first)
    assert main(args) == 130
    assert "continue with the same command" in capsys.readouterr().err
    assert not (out / "metrics.json").exists()
    assert sorted(p.name for p in (out / "episodes").iterdir()) == [
        "episode_000.csv", "episode_000.npz", "episode_001.csv", "episode_001.npz"]
    (out / "episodes" / ".episode_002.npz.tmp").write_bytes(b"half an episode")  # as a kill mid-write leaves

    second = _Driven()
    monkeypatch.setattr(runner, "run_episode", second)
    assert main(args) == 0
    assert second.seeds == [seeds[2]]  # only the missing episode is driven
    assert "2 of 3 episodes are there; driving the other 1" in capsys.readouterr().err
    assert (out / "config.yaml").read_text() == (full_run / "config.yaml").read_text()
    got, want = (json.loads((d / "metrics.json").read_text()) for d in (out, full_run))
    assert _without_timings(got) == _without_timings(want)
    assert sorted(p.name for p in (out / "episodes").iterdir()) == sorted(
        p.name for p in (full_run / "episodes").iterdir())


def test_evaluate__lost_last_episode_is_redriven_on_ray_path_too(full_run, tmp_path, monkeypatch):
    # The Ray branch (--jobs N) with its task runner made serial: only missing episodes become tasks.
    from tendency import fanout

    out = tmp_path / "run"
    out.mkdir()
    for p in [full_run / "config.yaml", *sorted((full_run / "episodes").iterdir())]:
        target = out / p.relative_to(full_run)
        target.parent.mkdir(exist_ok=True)
        target.write_bytes(p.read_bytes())
    (out / "episodes" / "episode_002.npz").unlink()  # the .csv alone does not count
    tasks_seen = []

    def serial_tasks(fn, items, *, jobs=1, address=None, on_result=None):
        tasks_seen.extend(items)
        return fanout.map_tasks(fn, items, on_result=on_result)

    monkeypatch.setattr(runner, "uses_ray", lambda jobs, address: True)
    monkeypatch.setattr(runner, "map_tasks", serial_tasks)
    assert main([*EVALUATE, "--episodes", "3", "--jobs", "2", "--out", str(out)]) == 0
    seeds = yaml.safe_load((full_run / "config.yaml").read_text())["episode_seeds"]
    assert [seed for _, seed, _ in tasks_seen] == [seeds[2]]
    got, want = (json.loads((d / "metrics.json").read_text()) for d in (out, full_run))
    assert _without_timings(got) == _without_timings(want)


@pytest.mark.parametrize("change,needle", [
    (["--seed", "1"], "(seed: 0 there, 1 here)"),
    (["--duration", "3"], "(scenario_config.duration_s: 2.0 there, 3.0 here)"),
    (["--episodes", "4"], "(episodes: 3 there, 4 here)"),
])
def test_evaluate__unfinished_run_of_another_configuration_is_refused(full_run, tmp_path, capsys, change, needle):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.yaml").write_bytes((full_run / "config.yaml").read_bytes())
    before = _snapshot(out)
    argv = [*EVALUATE, "--episodes", "3", "--out", str(out)]
    for flag, value in zip(change[::2], change[1::2]):
        argv[argv.index(flag) + 1] = value
    assert main(argv) == 2
    err = _one_line_error(capsys)
    assert "holds an unfinished evaluation of another configuration" in err and needle in err, err
    assert _snapshot(out) == before


def test_evaluate__finished_run_is_not_redone(full_run, capsys):
    before = _snapshot(full_run)
    assert main([*EVALUATE, "--episodes", "3", "--out", str(full_run)]) == 2
    assert "already exists and is not empty" in _one_line_error(capsys)
    assert _snapshot(full_run) == before


@pytest.mark.parametrize("foreign", ["config.yaml of a stress run", "another file"])
def test_evaluate__directory_that_is_not_an_unfinished_evaluation_is_refused(tmp_path, capsys, foreign):
    out = tmp_path / "run"
    out.mkdir()
    if foreign == "another file":
        (out / "notes.txt").write_text("mine")
    else:
        (out / "config.yaml").write_text("command: stress\n")
    before = _snapshot(out)
    assert main([*EVALUATE, "--episodes", "1", "--out", str(out)]) == 2
    assert "already exists and is not empty" in _one_line_error(capsys)
    assert _snapshot(out) == before


def test_evaluate__sigterm_keeps_the_finished_episodes_and_says_how_to_continue(tmp_path, monkeypatch):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    args = ["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--duration", "8", "--seed", "5",
            "--episodes", "4", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "tendency.cli", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "episodes" / "episode_000.npz").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be signalled"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted; the finished episodes are kept" in err and "Traceback" not in err
    kept = sorted((out / "episodes").glob("episode_*.npz"))
    assert kept and not (out / "metrics.json").exists()

    driven = _Driven()
    monkeypatch.setattr(runner, "run_episode", driven)
    assert main(args) == 0
    assert len(driven.seeds) == 4 - len(kept)
    m = json.loads((out / "metrics.json").read_text())
    assert m["episodes"] == 4 and len(m["per_episode"]) == 4
    assert [e["seed"] for e in m["per_episode"]] == yaml.safe_load((out / "config.yaml").read_text())["episode_seeds"]

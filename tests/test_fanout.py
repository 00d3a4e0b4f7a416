"""fanout.map_tasks: serial without Ray, Ray tasks in input order, one-line errors for bad settings."""
from __future__ import annotations

import sys

import pytest

from tendency.errors import ConfigError
from tendency.fanout import check_jobs, map_tasks, uses_ray


def _square(x: int) -> int:
    return x * x


def test_serial__in_order_without_importing_ray(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # any import of ray would now fail
    seen = []
    assert map_tasks(_square, [3, 1, 2], on_result=lambda k, r: seen.append((k, r))) == [9, 1, 4]
    assert seen == [(0, 9), (1, 1), (2, 4)] and not uses_ray(1, None)


def test_ray__results_in_input_order_and_every_result_reported():
    def cube(x: int) -> int:  # local, so that Ray ships it by value (this test module is not on the workers' path)
        return x ** 3

    seen = {}
    assert map_tasks(cube, list(range(6)), jobs=2, on_result=lambda k, r: seen.__setitem__(k, r)) == \
        [k ** 3 for k in range(6)]
    assert seen == {k: k ** 3 for k in range(6)}
    import ray

    assert not ray.is_initialized()  # the local Ray it started is shut down again


def test_check_jobs__one_line_errors():
    with pytest.raises(ConfigError, match="--jobs: must be >= 1, got 0"):
        check_jobs(0)
    check_jobs(2)


def test_ray__sigterm_is_an_interrupt_and_the_handler_comes_back():
    # Ray's driver would answer SIGTERM with a stack dump and an abort; the commands need a clean interrupt.
    import os
    import signal
    import time

    from tendency.fanout import ray_session

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        with ray_session(1):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
    assert signal.getsignal(signal.SIGTERM) == before


# ------------------------------------------------------------------------------------------------ --ray-address
def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_check_address__nothing_listening_is_one_line_at_once():
    import time

    from tendency.fanout import check_address

    port = _free_port()
    started = time.monotonic()
    with pytest.raises(ConfigError,
                       match=rf"^--ray-address: nothing listens at 127.0.0.1:{port} \(connection refused\)"):
        check_jobs(1, f"127.0.0.1:{port}")
    with pytest.raises(ConfigError, match="--ray-address: nothing listens"):
        check_address(f"ray://127.0.0.1:{port}")
    assert time.monotonic() - started < 5


@pytest.mark.parametrize("address", ["bad", "127.0.0.1:", "127.0.0.1:port", ":6379", "127.0.0.1:70000", " "])
def test_check_address__not_an_address(address):
    from tendency.fanout import check_address

    with pytest.raises(ConfigError, match=r"^--ray-address: "):
        check_address(address)


def test_check_address__a_server_that_is_not_ray():
    import http.server
    import socket
    import threading

    from tendency.fanout import check_address

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    silent = socket.socket()  # accepts connections (the kernel's backlog) and never answers
    silent.bind(("127.0.0.1", 0))
    silent.listen(4)
    try:
        with pytest.raises(ConfigError, match=r"does not answer as a Ray cluster's GCS \(UNAVAILABLE\)"):
            check_address(f"127.0.0.1:{server.server_address[1]}")
        with pytest.raises(ConfigError, match=r"does not answer as a Ray cluster's GCS \(DEADLINE_EXCEEDED\)"):
            check_address(f"127.0.0.1:{silent.getsockname()[1]}", timeout_s=0.5)
    finally:
        server.shutdown()
        silent.close()


def test_check_address__auto_without_a_cluster(monkeypatch):
    import ray._private.services as services

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setattr(services, "find_gcs_addresses", lambda: [])  # no GCS process on this machine
    monkeypatch.setattr(services, "find_bootstrap_address", lambda temp_dir: None)  # nothing `ray start`ed
    with pytest.raises(ConfigError, match=r"^--ray-address: auto: no running Ray cluster found"):
        check_jobs(1, "auto")


def _fake_init(monkeypatch, behaviour):
    """ray.init replaced by ``behaviour`` (as a cluster join would run it), ray reported not initialised."""
    import threading

    import ray

    release = threading.Event()
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", lambda **kwargs: behaviour(release, kwargs))
    return release


def test_join__ctrl_c_interrupts_a_hanging_connection_at_once(monkeypatch):
    import os
    import signal
    import threading
    import time

    from tendency.fanout import ray_session

    release = _fake_init(monkeypatch, lambda release, kwargs: release.wait(60))
    # Python's own Ctrl-C handler, also where the test runs in a background job (which inherits SIGINT ignored)
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    before = signal.getsignal(signal.SIGTERM)
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    started = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            with ray_session(1, "127.0.0.1:6379"):
                pass
    finally:
        release.set()
        timer.cancel()
        signal.signal(signal.SIGINT, previous_int)
    assert time.monotonic() - started < 2 and signal.getsignal(signal.SIGTERM) == before


def test_join__a_connection_that_never_completes_ends_after_the_deadline(monkeypatch):
    import time

    import tendency.fanout as fanout

    release = _fake_init(monkeypatch, lambda release, kwargs: release.wait(60))
    monkeypatch.setattr(fanout, "RAY_INIT_TIMEOUT_S", 0.5)
    started = time.monotonic()
    try:
        with pytest.raises(ConfigError,
                           match=r"^--ray-address: 10.0.0.9:6379 answered, but Ray did not connect within"):
            with fanout.ray_session(1, "10.0.0.9:6379"):
                pass
    finally:
        release.set()
    assert time.monotonic() - started < 3


def test_join__a_refusal_is_one_line_and_workers_get_this_checkout(monkeypatch):
    import pathlib

    import tendency
    from tendency.fanout import ray_session

    seen = {}

    def refuse(release, kwargs):
        seen.update(kwargs)
        raise ConnectionError("Token authentication is enabled\non this client, but it has no token")

    _fake_init(monkeypatch, refuse)
    with pytest.raises(ConfigError, match=r"^--ray-address: h:1: Token authentication is enabled on this client, "
                                          r"but it has no token$"):
        with ray_session(1, "h:1"):
            pass
    src = pathlib.Path(tendency.__file__).resolve().parent.parent
    assert seen["address"] == "h:1" and seen["runtime_env"] == {"env_vars": {"PYTHONPATH": str(src)}}


def test_worker_runtime_env__none_for_an_installed_package(monkeypatch):
    import tendency
    from tendency.fanout import worker_runtime_env

    monkeypatch.setattr(tendency, "__file__", "/usr/lib/python3/site-packages/tendency/__init__.py")
    assert worker_runtime_env() is None


@pytest.mark.parametrize("command", [
    ["stress", "--agent", "mpc", "--families", "hard-brake", "--episodes-per-family", "1", "--seed", "0"],
    ["evaluate", "--agent", "mpc", "--scenario", "cut-in", "--episodes", "1", "--seed", "0"],
    ["train", "--scenario", "cut-in", "--steps", "10"],
])
def test_cli__unreachable_ray_address_fails_fast_before_writing(tmp_path, capsys, command):
    import time

    from tendency.cli import main

    started = time.monotonic()
    rc = main([*command, "--ray-address", f"127.0.0.1:{_free_port()}", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("tendency: error: --ray-address: nothing listens at 127.0.0.1:")
    assert len(err.splitlines()) == 1 and not (tmp_path / "run").exists()
    assert time.monotonic() - started < 10

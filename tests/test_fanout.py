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

"""The control loop runs without the cyclic garbage collector (tendency.realtime)."""
from __future__ import annotations

import gc

from tendency import realtime
from tendency.evaluation.rollout import run_episode


def test_collector_off__disables_the_collector_in_the_block_and_restores_it():
    assert gc.isenabled()
    with realtime.collector_off():
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0  # what existed before the first episode is frozen, never scanned
    assert gc.isenabled()
    realtime.thaw()
    assert gc.get_freeze_count() == 0


def test_collector_off__restores_the_collector_when_the_loop_raises():
    try:
        with realtime.collector_off():
            raise RuntimeError("a failing episode")
    except RuntimeError:
        pass
    assert gc.isenabled()
    realtime.thaw()


def test_collector_off__the_last_episode_s_cycles_are_collected_before_the_next():
    class Node:
        def __init__(self):
            self.me = self

    with realtime.collector_off():
        Node()  # a cycle made inside the loop stays until ...
        assert any(type(o) is Node for o in gc.get_objects())
    with realtime.collector_off():  # ... the next episode starts
        assert not any(type(o) is Node for o in gc.get_objects())
    realtime.thaw()


def test_run_episode__steps_with_the_collector_off_and_gives_it_back():
    from tendency.agents.planner_agents import MpcAgent
    from tendency.scenarios import make_scenario

    seen = []

    class Probe(MpcAgent):
        def act(self, scene):
            seen.append(gc.isenabled())
            return super().act(scene)

    env = make_scenario("dense-highway", duration_s=0.5)
    try:
        log = run_episode(env, Probe(), seed=0)
    finally:
        realtime.thaw()
    assert log.steps == len(seen) == 5 and not any(seen)
    assert gc.isenabled()

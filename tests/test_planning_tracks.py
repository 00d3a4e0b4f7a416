"""Object permanence (planning/tracks.py): a vehicle that drops out of the scene for a moment stays in the
planner's scene, predicted from where it was last seen; the stress episode that found the gap."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import make_scene

from tendency.planning.config import PlannerConfig
from tendency.planning.tracks import TrackMemory
from tendency.stress.runner import AgentChoice, EpisodeTask, run_stress_episode


def _at(scene, time, keep):
    """``scene`` at ``time`` with only the traffic rows ``keep`` (a perception dropout of the others)."""
    keep = np.asarray(keep, dtype=bool)
    return dataclasses.replace(scene, time=time, traffic=scene.traffic[keep], traffic_ids=scene.traffic_ids[keep])


def test_track_memory__puts_a_vanished_vehicle_back_where_it_would_be_until_the_hold_ends():
    memory = TrackMemory(hold_s=0.5, default_size=(5.0, 2.0))
    scene = make_scene([0, 3.5, 0, 12], [[20, 3.5, 0, 7], [-30, 0, 0, 10]])
    assert memory.fill(scene) is scene  # nothing missing: the scene itself
    for k in range(1, 6):  # the leader (id 0) drops out for 0.5 s
        filled = memory.fill(_at(scene, 0.1 * k, [False, True]))
        assert filled.traffic_ids.tolist() == [1, 0]
        np.testing.assert_allclose(filled.traffic[1], [20 + 7 * 0.1 * k, 3.5, 0, 7])  # constant velocity
    assert memory.fill(_at(scene, 0.6, [False, True])).traffic_ids.tolist() == [1]  # held 0.5 s, then gone
    assert memory.held == 5


def test_track_memory__keeps_sizes_forgets_at_a_new_episode_and_is_off_at_zero():
    sized = make_scene([0, 3.5, 0, 12], [[20, 3.5, 0, 7], [40, 0, 0, 8]], sizes=[[15.0, 2.5], [5.0, 2.0]])
    memory = TrackMemory(hold_s=0.5, default_size=(5.0, 2.0))
    memory.fill(sized)
    filled = memory.fill(_at(dataclasses.replace(sized, traffic_size=sized.traffic_size[[1]]), 0.1, [False, True]))
    np.testing.assert_allclose(filled.traffic_size, [[5.0, 2.0], [15.0, 2.5]])  # the truck keeps its length
    assert memory.fill(_at(sized, 0.0, [False, True])).traffic_ids.tolist() == [1]  # the clock went back: forget
    off = TrackMemory(hold_s=0.0, default_size=(5.0, 2.0))
    off.fill(sized)
    assert off.fill(_at(sized, 0.1, [False, True])).traffic_ids.tolist() == [1]
    assert PlannerConfig().track_hold_s == 0.5  # on by default


@pytest.mark.parametrize("planner, collides, min_gap", [
    ((("track_hold_s", 0.0), ("step_iterations", None)), True, None),
    ((("track_hold_s", 0.0),), False, (0.0, 0.8)),
    ((), False, (1.2, float("inf"))),
])
def test_noisy_family__a_leader_lost_for_four_steps_is_still_a_leader(planner, collides, min_gap):
    """The 3 000-episode suite's one at-fault collision (seed 0, ``noisy`` #219, learned tendency): changing into
    the middle lane behind a car at 7 m/s, the ego lost that car for steps 75-78 (a dropout), committed to the
    lane it saw empty and sped up; when the car came back the bumper gap was 1.4 m at 4.8 m/s closing. Planning
    on each step's scene alone (``track_hold_s: 0``) without the step budget it still collides; with the budget
    (whose unfinished plans are checked instead of solved on) it comes within half a metre; with the default
    track memory it keeps more than a metre."""
    record = run_stress_episode(EpisodeTask(agent=AgentChoice("tendency", planner=planner), family="noisy",
                                            index=219, seed=0))
    assert record["collided"] == collides
    if not collides:
        assert record["end_reason"] == "time_limit" and not record["off_road"]
        assert min_gap[0] <= record["min_distance_m"] < min_gap[1]

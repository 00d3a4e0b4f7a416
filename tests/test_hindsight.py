"""The hindsight rule of r_dt: the lane that turned out most open, judged on the episode's recorded traffic
(tendency.learning.hindsight), its relabelling of the replay buffer in training, resume and online learning."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from gymnasium import spaces

from tendency.cli import main
from tendency.errors import ConfigError
from tendency.learning.config import learning_config_from
from tendency.learning.harness import checkpoint as ckpt
from tendency.learning.harness.callback import relabel_last_transitions
from tendency.learning.hindsight import NO_LANE, TrafficRecord, hindsight_lanes, hindsight_progress
from tendency.learning.policy import load_model, resolve_checkpoint
from tendency.learning.train import resolve_run, start_run, train_seed
from tendency.prediction.idm import IdmParams
from training_helpers import TINY

DT = 0.1
CENTRES = np.array([0.0, 3.5, 7.0])
GHOST = dict(dt=DT, desired_speed=20.0, params=IdmParams(), vehicle_length=5.0, max_decel=3.0)


def _record(ego_s, ego_v, lanes, leaders):
    """A record of K snapshots: the ego (s, v, lane per snapshot) and leaders {id: [(s, d, v) per snapshot]}."""
    rec = TrafficRecord()
    for k in range(len(ego_s)):
        rec.ego.append((float(ego_s[k]), float(ego_v[k]), int(lanes[k])))
        rec.traffic.append({vid: tuple(map(float, rows[k])) for vid, rows in leaders.items() if rows[k] is not None})
    rec.lengths = {vid: 5.0 for vid in leaders}
    return rec


def _leader(s0, d, speeds):
    """(s, d, v) of a leader starting at s0 that drives ``speeds`` (one per snapshot)."""
    s = s0 + np.concatenate([[0.0], np.cumsum(np.asarray(speeds[:-1]) * DT)])
    return [(si, d, vi) for si, vi in zip(s, speeds)]


def test_hindsight__the_lane_whose_leader_actually_sped_up_wins_where_the_forecast_says_otherwise():
    # the ego at 10 m/s in the middle lane; lane 0's leader drives 12 m/s throughout, lane 2's leader 10 m/s
    # for 1 s, then 18 m/s. Algorithm 1's forecast (leader keeps its speed) prefers lane 0; hindsight lane 2.
    k = 101
    ego_s = 10.0 * DT * np.arange(k)
    leaders = {1: _leader(40.0, 0.0, [12.0] * k),
               2: _leader(40.0, 7.0, [10.0] * 10 + [18.0] * (k - 10)),
               3: _leader(30.0, 3.5, [8.0] * k)}
    rec = _record(ego_s, [10.0] * k, [1] * k, leaders)
    ego_s_, ego_v, lanes, traffic, lengths, _ = rec.arrays()
    progress, steps = hindsight_progress(ego_s_, ego_v, traffic, lengths, CENTRES, 3.5, horizon=80, **GHOST)
    assert steps[0] == 80 and steps[-1] == 1
    assert progress[0, 2] > progress[0, 0] > progress[0, 1]
    lanes_h = hindsight_lanes(rec, lane_centres=CENTRES, lane_width=3.5, horizon=80, min_steps=30, margin=2.0, **GHOST)
    assert lanes_h[0] == 2
    assert np.all(lanes_h[-29:] == NO_LANE) and lanes_h[-31] != NO_LANE  # too close to the end to judge
    first = hindsight_lanes(rec, lane_centres=CENTRES, lane_width=3.5, horizon=80, min_steps=30, margin=2.0,
                            first_only=True, **GHOST)
    assert first.tolist() == [2]


def test_hindsight__a_car_alongside_leads_its_lane_and_an_empty_lane_is_free():
    k = 51
    ego_s = 15.0 * DT * np.arange(k)
    leaders = {1: _leader(-2.0, 0.0, [15.0] * k),  # alongside in lane 0, same speed: the ghost must fall behind
               2: _leader(20.0, 3.5, [10.0] * k)}  # own lane: a slower leader ahead
    rec = _record(ego_s, [15.0] * k, [1] * k, leaders)
    ego_s_, ego_v, _, traffic, lengths, _ = rec.arrays()
    progress, _ = hindsight_progress(ego_s_, ego_v, traffic, lengths, CENTRES, 3.5, horizon=50, **GHOST)
    free = progress[0, 2]  # lane 2 has nobody: the ghost accelerates toward its desired speed
    assert free > 15.0 * 5.0 > 15.0 * 5.0 - 20.0 > progress[0, 0]  # alongside: it brakes to slot in behind
    assert progress[0, 1] < 15.0 * 5.0 - 20.0  # behind the slower leader
    # a vehicle that leaves the record (recycled, out of range) is simply absent from later snapshots
    leaders[3] = [(60.0, 7.0, 5.0)] * 5 + [None] * (k - 5)
    rec = _record(ego_s, [15.0] * k, [1] * k, leaders)
    ego_s_, ego_v, _, traffic, lengths, ids = rec.arrays()
    assert ids.tolist() == [1, 2, 3] and np.isnan(traffic[10, 2]).all()
    later, _ = hindsight_progress(ego_s_, ego_v, traffic, lengths, CENTRES, 3.5, horizon=50, **GHOST)
    assert later[0, 2] < free  # braking toward it while it was there costs some progress
    assert later[10, 2] == pytest.approx(progress[10, 2])  # gone: lane 2 is free again


def test_relabel_last_transitions__adds_to_the_newest_rows_across_the_buffer_end():
    buf = ReplayBuffer(5, spaces.Box(-1, 1, (1,)), spaces.Box(-1, 1, (1,)), device="cpu")
    for r in range(7):  # rows hold rewards 5, 6, 2, 3, 4 after wrapping; pos = 2
        buf.add(np.zeros(1), np.zeros(1), np.zeros(1), np.array([float(r)]), np.array([False]), [{}])
    relabel_last_transitions(buf, [10.0, 20.0, 30.0])  # the last three added: rewards 4, 5, 6
    np.testing.assert_allclose(buf.rewards[:, 0], [25.0, 36.0, 2.0, 3.0, 14.0])
    with pytest.raises(RuntimeError):
        relabel_last_transitions(buf, np.zeros(6))


HINDSIGHT = {**TINY, "reward": {"open_lane_rule": "hindsight", "hindsight_s": 2.0, "hindsight_min_s": 1.0}}


@pytest.fixture(scope="module")
def hindsight_run(tmp_path_factory):
    spec = resolve_run(scenario="dense-highway", steps=120, seeds=(0,), overrides=HINDSIGHT)
    out = tmp_path_factory.mktemp("hindsight")
    start_run(out, spec)
    return spec, out, train_seed(spec, 0, out / "seed_0", show_progress=False)


def test_train_hindsight__the_buffer_holds_each_episodes_return_once_it_has_ended(hindsight_run):
    _, out, summary = hindsight_run
    state = ckpt.read_checkpoint(out / "seed_0" / ckpt.FILENAME)
    rewards = np.asarray(state.replay_buffer["rewards"]).reshape(-1)
    returns = [p["return"] for p in summary["return_curve"]]
    assert len(returns) == 3 and rewards.shape[0] == 120
    np.testing.assert_allclose([rewards[40 * k:40 * (k + 1)].sum() for k in range(3)], returns, rtol=1e-5)
    episodes = (out / "seed_0" / "episodes.csv").read_text().splitlines()
    tendency_terms = [float(row.split(",")[7]) for row in episodes[1:]]
    assert any(t != 0.0 for t in tendency_terms)  # r_dt arrives with the episode's end


def test_train_hindsight__interrupt_mid_episode_then_resume_matches_the_uninterrupted_run(hindsight_run, tmp_path):
    spec, out, reference = hindsight_run
    seed_dir = tmp_path / "seed_0"
    assert train_seed(spec, 0, seed_dir, show_progress=False, stop_after=60) is None  # mid-episode 2
    resumed = train_seed(spec, 0, seed_dir, show_progress=False)
    assert [p["return"] for p in resumed["return_curve"]] == [p["return"] for p in reference["return_curve"]]
    a = load_model(resolve_checkpoint(out / "seed_0"), scenario="dense-highway", n_lanes=3)[0].policy.state_dict()
    b = load_model(resolve_checkpoint(seed_dir), scenario="dense-highway", n_lanes=3)[0].policy.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_online_hindsight__transitions_wait_for_their_judgement_and_the_episode_end_stores_the_rest(hindsight_run,
                                                                                                     tmp_path):
    _, out, _ = hindsight_run
    dst = tmp_path / "online"
    assert main(["evaluate", "--agent", "tendency", "--checkpoint", str(out / "seed_0"), "--scenario",
                 "dense-highway", "--episodes", "2", "--seed", "3", "--duration", "3", "--online",
                 "--out", str(dst)]) == 0
    m = json.loads((dst / "metrics.json").read_text())["checkpoint"]
    # 2 episodes of 30 steps, 29 transitions each, judged over 2 s (20 steps): of the first episode's, 10 are
    # stored while it drives and the other 19 when the second starts; of the second's, the 10 judged in time
    assert m["online_transitions"] == 29 + 10 and m["online_updates"] == 39


def test_config__hindsight_settings_are_checked():
    with pytest.raises(ConfigError, match="reward.hindsight_min_s"):
        learning_config_from({"reward": {"open_lane_rule": "hindsight", "hindsight_s": 2.0, "hindsight_min_s": 3.0}})
    with pytest.raises(ConfigError, match="reward.open_lane_rule"):
        learning_config_from({"reward": {"open_lane_rule": "oracle"}})

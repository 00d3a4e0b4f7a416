from __future__ import annotations

import importlib.util
import os
import pathlib

import numpy as np
import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from tendency.perception.scene import LaneMap, Scene  # noqa: E402


REPO = pathlib.Path(__file__).resolve().parents[1]


def load_script(relative: str):
    """A stand-alone script of the repository (``benchmarks/NAME.py``, ``scripts/NAME.py``) as a module."""
    path = REPO / relative
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def make_scene(ego, traffic=(), control=None, time=0.0, lane_map=None, sizes=None) -> Scene:
    traffic = np.array(traffic, dtype=float).reshape(-1, 4)
    ego = np.asarray(ego, dtype=float)
    return Scene(time=time, ego=ego, traffic=traffic, lane_map=lane_map or LaneMap(),
                 traffic_ids=np.arange(len(traffic)),
                 ego_control=np.array([ego[3], 0.0]) if control is None else np.asarray(control, float),
                 traffic_size=None if sizes is None else np.asarray(sizes, dtype=float).reshape(-1, 2))


@pytest.fixture(scope="session")
def planner():
    from tendency.planning.nmpc import TendencyPlanner

    return TendencyPlanner()

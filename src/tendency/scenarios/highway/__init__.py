"""The highway-env adapter: builds and steps a highway-env road, and speaks Frenet numpy arrays.

Everything specific to highway-env lives in this package (:mod:`.road`, :mod:`.vehicles`, :mod:`.simulator`); :class:`~tendency.scenarios.env.DrivingEnv`
only sees the :class:`~tendency.scenarios.simulator.Simulator` interface (reset, apply_control or
apply_plant_input, advance, states), which the SUMO and replay backends implement too.

Frames. Our Frenet ``(s, d)`` has ``d`` positive to the left; highway-env's world frame has ``y``
pointing to the right of the driving direction. The mapping is ``x = s``, ``y = -d``,
``heading_he = -heading``. Lane ``j`` (0 = rightmost) is highway-env lane index ``j`` with centre
``y = -j * lane_width``, so highway-env's side lanes (index +-1) are the geometric neighbours and
MOBIL works unchanged.

The road is stepped directly (``road.act(); road.step(1 / f)``); highway-env's ``AbstractEnv`` and its
pandas observation are not used. :class:`StraightRoad` and :class:`StraightRoadNetwork` reproduce
``Road``/``RoadNetwork`` behaviour exactly on one straight road, only faster.
"""
from __future__ import annotations

from tendency.scenarios.highway.simulator import HighwaySimulator
from tendency.scenarios.highway.vehicles import StaticObstacle, TrafficVehicle

__all__ = ["HighwaySimulator", "StaticObstacle", "TrafficVehicle"]

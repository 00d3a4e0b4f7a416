"""Small CommonRoad 2020a scenario files written by the tests themselves (no shared data needed).

A straight road of parallel lanes along a direction ``angle`` from ``origin`` (lanes that may change width along
it, ``Road.end_widths``); each lane is two lanelets
(a lanelet and its successor), and an on-ramp lanelet joins at an angle (it is no lane of the road). Vehicles
are given in the road's own frame (``s`` from the road's start, ``d`` from the centre of lane 0, heading
relative to the road) and written in world coordinates.
"""
from __future__ import annotations

import gzip
import pathlib
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Road:
    widths: tuple[float, ...] = (3.2, 3.6, 4.0)  # [m] lane 0 (rightmost) first
    length: float = 300.0  # [m]
    split_at: float = 120.0  # [m] where each lane's first lanelet ends and its successor begins
    angle: float = 0.5  # [rad] direction of the road in the world frame
    origin: tuple[float, float] = (100.0, -40.0)  # world position of the road's start on lane 0's centre
    # [m] the lanes' widths at the road's end, each changing linearly along it from ``widths`` (lane 0's right
    # edge stays where it is); None: the same all along
    end_widths: tuple[float, ...] | None = None

    def boundaries(self) -> np.ndarray:
        """d of the lane boundaries at the road's start, lane 0's centre at d = 0."""
        return np.concatenate([[0.0], np.cumsum(self.widths)]) - self.widths[0] / 2.0

    def boundaries_at(self, s) -> np.ndarray:
        """(k, m + 1) d of the lane boundaries at each ``s``."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        start = np.asarray(self.widths, dtype=float)
        end = start if self.end_widths is None else np.asarray(self.end_widths, dtype=float)
        widths = start + np.clip(s / self.length, 0.0, 1.0)[:, None] * (end - start)
        return self.boundaries()[0] + np.concatenate([np.zeros((s.size, 1)), np.cumsum(widths, axis=1)], axis=1)

    def world(self, s, d) -> np.ndarray:
        s, d = np.broadcast_arrays(np.asarray(s, float), np.asarray(d, float))
        c, si = np.cos(self.angle), np.sin(self.angle)
        return np.stack([self.origin[0] + c * s - si * d, self.origin[1] + si * s + c * d], axis=-1)


@dataclass(frozen=True)
class Vehicle:
    obstacle_id: int
    length: float
    width: float
    s: np.ndarray  # (k,) per recorded step
    d: np.ndarray
    heading: np.ndarray  # relative to the road
    speed: np.ndarray
    first_step: int = 0


def constant_speed(obstacle_id: int, s0: float, d: float, speed: float, steps: int, *, length: float = 4.5,
                   width: float = 1.8, first_step: int = 0, dt: float = 0.1) -> Vehicle:
    """A vehicle driving straight along ``d`` at ``speed`` for ``steps`` recorded steps."""
    t = np.arange(steps) * dt
    return Vehicle(obstacle_id, length, width, s0 + speed * t, np.full(steps, d), np.zeros(steps),
                   np.full(steps, speed), first_step)


def _points(xy: np.ndarray) -> str:
    return "".join(f"<point><x>{x:.6f}</x><y>{y:.6f}</y></point>" for x, y in xy)


def _lanelet(lid: int, left: np.ndarray, right: np.ndarray, *, adj_left: int | None, adj_right: int | None,
             successor: int | None, predecessor: int | None) -> str:
    parts = [f'<lanelet id="{lid}"><leftBound>{_points(left)}<lineMarking>dashed</lineMarking></leftBound>',
             f"<rightBound>{_points(right)}<lineMarking>dashed</lineMarking></rightBound>"]
    if predecessor is not None:
        parts.append(f'<predecessor ref="{predecessor}"/>')
    if successor is not None:
        parts.append(f'<successor ref="{successor}"/>')
    if adj_left is not None:
        parts.append(f'<adjacentLeft ref="{adj_left}" drivingDir="same"/>')
    if adj_right is not None:
        parts.append(f'<adjacentRight ref="{adj_right}" drivingDir="same"/>')
    parts.append("<laneletType>highway</laneletType></lanelet>")
    return "".join(parts)


def _state(tag: str, xy, orientation: float, step: int, speed: float) -> str:
    return (f"<{tag}><position><point><x>{xy[0]:.6f}</x><y>{xy[1]:.6f}</y></point></position>"
            f"<orientation><exact>{orientation:.6f}</exact></orientation><time><exact>{step}</exact></time>"
            f"<velocity><exact>{speed:.6f}</exact></velocity><acceleration><exact>0.0</exact></acceleration>"
            f"</{tag}>")


def scenario_xml(road: Road, vehicles: list[Vehicle], dt: float = 0.1) -> str:
    bounds = road.boundaries()
    lanelets = []
    n = len(road.widths)
    segments = ((0.0, road.split_at), (road.split_at, road.length))
    for seg, (s_lo, s_hi) in enumerate(segments):
        s = np.linspace(s_lo, s_hi, 7)
        along = road.boundaries_at(s)
        for j in range(n):
            lid = 100 * (seg + 1) + j
            lanelets.append(_lanelet(
                lid, road.world(s, along[:, j + 1]), road.world(s, along[:, j]),
                adj_left=lid + 1 if j + 1 < n else None, adj_right=lid - 1 if j > 0 else None,
                successor=lid + 100 if seg == 0 else None, predecessor=lid - 100 if seg == 1 else None))
    # an on-ramp joining lane 0 from the right at an angle: not a lane of the straight road
    s = np.linspace(0.0, road.split_at, 7)
    ramp_d = bounds[0] - 3.5 - np.linspace(25.0, 0.0, 7)
    lanelets.append(_lanelet(900, road.world(s, ramp_d + 3.5), road.world(s, ramp_d), adj_left=None, adj_right=None,
                             successor=None, predecessor=None))
    obstacles = []
    for v in vehicles:
        xy = road.world(v.s, v.d)
        orientation = v.heading + road.angle
        states = [_state("initialState", xy[0], orientation[0], v.first_step, v.speed[0])]
        states += ["<trajectory>"] + [_state("state", xy[k], orientation[k], v.first_step + k, v.speed[k])
                                      for k in range(1, len(v.s))] + ["</trajectory>"]
        obstacles.append(f'<dynamicObstacle id="{v.obstacle_id}"><type>car</type><shape><rectangle>'
                         f"<length>{v.length}</length><width>{v.width}</width></rectangle></shape>"
                         + "".join(states) + "</dynamicObstacle>")
    return ('<?xml version="1.0" ?>\n<commonRoad author="tendency tests" affiliation="tendency" source="tests" '
            f'benchmarkID="DEU_Test-1_1_T-1" commonRoadVersion="2020a" date="2026-01-01" timeStepSize="{dt}">'
            '<location><geoNameId>999</geoNameId><gpsLatitude>999</gpsLatitude><gpsLongitude>999</gpsLongitude>'
            '</location><scenarioTags><highway/></scenarioTags>'
            + "".join(lanelets) + "".join(obstacles) + "</commonRoad>\n")


def write_scenario(path: pathlib.Path, road: Road, vehicles: list[Vehicle], dt: float = 0.1) -> pathlib.Path:
    """Write the scenario to ``path`` (gzipped when it ends in ``.gz``)."""
    text = scenario_xml(road, vehicles, dt).encode()
    if path.name.endswith(".gz"):
        with gzip.open(path, "wb") as fh:
            fh.write(text)
    else:
        path.write_bytes(text)
    return path

"""The SUMO backend: SUMO's own car-following (Krauss) and lane-change (LC2013) models drive the traffic.

Run in-process through libsumo (the ``tendency[sumo]`` extra: ``eclipse-sumo`` and ``libsumo``); nothing to
set up. :class:`SumoSimulator` writes the road once (a straight edge of ``n_lanes`` lanes of ``lane_width``,
built by SUMO's ``netconvert`` into a temporary directory), and each ``reset`` starts a fresh SUMO simulation
seeded from the episode's generator (``--seed`` of SUMO: its driver imperfection ``sigma`` and its lane-change
decisions are random), places the traffic with :mod:`tendency.scenarios.placement` (the same initial traffic
as the highway-env backend for the same seed) and inserts the ego as a SUMO vehicle.

The ego is not driven by SUMO: its plant is :class:`~tendency.scenarios.ego.EgoPlant`, the highway-env
backend's, and each step moves the SUMO ego to the plant's pose (``vehicle.moveToXY``) with its speed
(``setPreviousSpeed``), so SUMO's traffic sees and reacts to it. Collisions and road departures are judged by
:class:`~tendency.scenarios.env.DrivingEnv` with exact boxes, as on every backend; SUMO only warns about its
own (``--collision.action warn``; collisions among traffic count in ``traffic_crashes``).

Frames: the edge runs along SUMO's +x from ``x_start`` (coordinates not normalised), so ``s = x`` of a
vehicle's centre; SUMO's ``y`` points left of the driving direction, ``d = y - y(lane 0's centre)``. A curved road
(``road_curvature``) is one edge whose shape follows the road's curvilinear frame
(:class:`~tendency.curvilinear.CurvilinearFrame`: lane 0's centre line is its reference line, the edge's shape the
road's middle, sampled every ``CURVE_SHAPE_STEP_M``); SUMO's world poses go through that frame both ways, and
the ego's plant follows the curvature as on the highway-env backend. SUMO
reports a vehicle's front bumper and its angle in degrees clockwise from north: ``heading = radians(90 -
angle)``. Lane changes take ``LANE_CHANGE_DURATION_S`` (SUMO's ``--lanechange.duration``, continuous lateral
motion), the scripted cut-in's too. libsumo runs one simulation per process: a second SUMO env in the same
process takes it over at its ``reset`` (the first one must not step afterwards).
"""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
from typing import Any

import numpy as np

from tendency.errors import ConfigError
from tendency.scenarios import cut_in
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.ego import EgoPlant
from tendency.scenarios.placement import (CUT_IN_FREE_GAP, FixedVehicle, Spawned, free_slot, lane_end_barriers,
                                          spawn_traffic)
from tendency.scenarios.simulator import uniform_lane_map

EDGE = "road"
EGO = "ego"
LANE_CHANGE_DURATION_S = 2.0  # [s] SUMO --lanechange.duration: a lane change moves sideways over this time
_SPEED_LIMIT = 40.0  # [m/s] the edge's speed limit: above every desired speed
CURVE_SHAPE_STEP_M = 2.0  # [m] between a curved edge's shape points (a chord's sagitta on a 250 m arc: 2 mm)
_owner: SumoSession | None = None  # the session whose simulation libsumo runs now


def _libsumo():
    """libsumo, with SUMO_HOME pointing at the eclipse-sumo wheel's data (its XML schemas and type maps)."""
    try:
        import sumo
    except ImportError:
        raise ConfigError("--simulator sumo: needs eclipse-sumo and libsumo; install tendency[sumo]") from None
    os.environ.setdefault("SUMO_HOME", sumo.SUMO_HOME)
    try:
        import libsumo
    except ImportError:
        raise ConfigError("--simulator sumo: needs libsumo; install tendency[sumo]") from None
    return libsumo


def _binary(name: str) -> str:
    import sumo

    path = os.path.join(sumo.SUMO_HOME, "bin", name)
    if not os.path.isfile(path):
        raise ConfigError(f"--simulator sumo: the eclipse-sumo wheel has no {name} ({path})")
    return path


class SumoSession:
    """libsumo runs one simulation per process: the session that starts one stops whichever runs, and a session
    whose simulation was taken over (or closed) refuses to step. Each session has a temporary folder for the
    files SUMO writes, removed on close; a forgotten session closes itself."""

    def __init__(self, prefix: str) -> None:
        self._sumo = _libsumo()
        self._dir = tempfile.mkdtemp(prefix=prefix)
        self._running = False

    def _start(self, args: list[str]) -> None:
        """Start a simulation with SUMO's command line ``args``, stopping the one running."""
        global _owner
        if _owner is not None and _owner._running:
            _owner._stop()
        self._sumo.start(args)
        _owner, self._running = self, True

    def _check_running(self) -> None:
        if _owner is not self or not self._running:
            raise RuntimeError("this SUMO simulation was closed or taken over by another env; call reset()")

    def close(self) -> None:
        """Stop the simulation and remove the session's files."""
        self._stop()
        shutil.rmtree(self._dir, ignore_errors=True)

    def _stop(self) -> None:
        global _owner
        if self._running and _owner is self:
            self._sumo.close()
            _owner = None
        self._running = False

    def __del__(self) -> None:  # a forgotten env must not leave SUMO running or files behind
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown: nothing left to report to
            pass


class SumoSimulator(SumoSession):
    """A SUMO world for one :class:`ScenarioConfig` (no static obstacles), seen in Frenet coordinates.

    Traffic rows are ordered by id: the scripted cut-in vehicle first (if any), then spawn order.
    """

    def __init__(self, config: ScenarioConfig) -> None:
        if config.obstacle_rows:
            raise ConfigError("--simulator sumo: static obstacles are not supported; use --simulator highway")
        self.config = config
        self.lane_map = uniform_lane_map(config)
        self.x_start = -(config.traffic_behind_m + config.recycle_behind_m + 500.0)
        self.x_end = config.route_length + config.recycle_ahead_m + _SPEED_LIMIT * config.duration_s + 500.0
        self.traffic_ids = np.zeros(0, dtype=int)
        self.traffic_static = np.zeros(0, dtype=bool)
        self.traffic_crashes = 0
        super().__init__("tendency-sumo-")
        self._frame = None  # a curved road's world <-> road frame
        if self.lane_map.curved:
            from tendency.curvilinear import CurvilinearFrame

            self._frame = CurvilinearFrame(self.lane_map, self.x_start, self.x_end)
        self._net = self._write_network()
        self._ego: EgoPlant | None = None
        self._rng: np.random.Generator | None = None
        self._steps = 0
        self._lane0_y = 0.0
        self._cut_in: str | None = None  # SUMO id of the scripted vehicle
        self._cut_in_done = False
        self._crashed: set[str] = set()
        self._sumo_ids: list[str] = []  # SUMO ids of the moving traffic rows, the first rows of traffic_ids
        # the barrier across each lane where it ends, a stationary obstacle as on highway-env (SUMO's own drivers
        # see the lane's end itself): rows [s, d, heading, speed] and sizes, after the moving traffic's
        barriers = lane_end_barriers(config)
        self._barrier_states = np.array([[s, self.lane_map.centres[lane], 0.0, 0.0] for lane, s, _, _ in barriers],
                                        dtype=float).reshape(-1, 4)
        self._barrier_sizes = np.array([[length, width] for _, _, length, width in barriers],
                                       dtype=float).reshape(-1, 2)

    # --- the road ----------------------------------------------------------------------------------
    def _write_network(self) -> str:
        """The road as SUMO's network: one edge (``EDGE``) for a road of whole lanes, else one edge per stretch
        between the points where a lane begins or ends (``EDGE``\\_k, each with the lanes that are there, joined
        lane to lane; a lane that ends has no successor, so SUMO's drivers leave it before its end)."""
        c = self.config
        nodes, edges, connections, net = (os.path.join(self._dir, f) for f in
                                          ("road.nod.xml", "road.edg.xml", "road.con.xml", "road.net.xml"))
        first, last = self.x_start, self.x_end
        if self._frame is not None:  # the frame's ends are not projected (its domain stops short of them)
            first, last = first + CURVE_SHAPE_STEP_M, last - CURVE_SHAPE_STEP_M
        cuts = sorted({float(s) for s in (*dict(c.lane_starts).values(), *dict(c.lane_ends).values())
                       if first < s < last})
        bounds = [first, *cuts, last]
        self._segments = []
        for k, (a, b) in enumerate(zip(bounds, bounds[1:])):
            mid = 0.5 * (a + b)
            lanes = [j for j in range(c.n_lanes) if self.lane_map.lane_exists(j, mid)]
            self._segments.append((EDGE if len(bounds) == 2 else f"{EDGE}_{k}", a, b, lanes[0], lanes[-1]))
        node_rows, edge_rows, connection_rows = [], [], []
        for k, (edge, a, b, lo, hi) in enumerate(self._segments):
            shape = ""
            middle_d = 0.5 * (lo + hi) * c.lane_width
            if self._frame is not None or len(self._segments) > 1:  # lanes spread either side of the road's middle
                if self._frame is None:
                    middle = np.array([[a, middle_d], [b, middle_d]])
                else:  # lane 0's centre on the frame's reference line
                    s = np.linspace(a, b, int(np.ceil((b - a) / CURVE_SHAPE_STEP_M)) + 1)
                    middle = self._frame.to_world(s, np.full(len(s), middle_d))
                shape = ' spreadType="center" shape="' + " ".join(f"{x:.4f},{y:.4f}" for x, y in middle) + '"'
                (x0, y0), (x1, y1) = middle[0], middle[-1]
            else:
                (x0, y0), (x1, y1) = (a, 0.0), (b, 0.0)
            if k == 0:
                node_rows.append(f'<node id="n0" x="{x0}" y="{y0}"/>')
            inner = ' radius="0"' if k + 1 < len(self._segments) else ""  # a junction of 0.1 m between stretches
            node_rows.append(f'<node id="n{k + 1}" x="{x1}" y="{y1}"{inner}/>')
            edge_rows.append(f'<edge id="{edge}" from="n{k}" to="n{k + 1}" numLanes="{hi - lo + 1}" '
                             f'width="{c.lane_width}" speed="{_SPEED_LIMIT}"{shape}/>')
            if k:
                before, _, _, lo_before, hi_before = self._segments[k - 1]
                connection_rows += [f'<connection from="{before}" to="{edge}" fromLane="{j - lo_before}" '
                                    f'toLane="{j - lo}"/>' for j in range(max(lo, lo_before), min(hi, hi_before) + 1)]
        with open(nodes, "w") as fh:
            fh.write("<nodes>" + "".join(node_rows) + "</nodes>\n")
        with open(edges, "w") as fh:
            fh.write("<edges>" + "".join(edge_rows) + "</edges>\n")
        args = [_binary("netconvert"), "--node-files", nodes, "--edge-files", edges, "-o", net,
                "--offset.disable-normalization", "true", "--no-turnarounds", "true", "--no-warnings", "true"]
        if connection_rows:
            with open(connections, "w") as fh:
                fh.write("<connections>" + "".join(connection_rows) + "</connections>\n")
            args[5:5] = ["--connection-files", connections]
        done = subprocess.run(args, capture_output=True, text=True)
        if done.returncode != 0:
            raise ConfigError(f"--simulator sumo: netconvert failed ({done.stderr.strip().splitlines()[-1:]})")
        return net

    # --- episode -----------------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, options: dict[str, Any] | None = None) -> None:
        """A new SUMO simulation: seed, traffic and ego from ``rng`` (``options`` are not used by this backend)."""
        c, traci = self.config, self._sumo
        self._rng = rng
        sumo_seed = int(rng.integers(2**31 - 1))  # SUMO's own randomness (driver imperfection, lane changes)
        step = 1.0 / c.sim_frequency
        self._start(["sumo", "-n", self._net, "--step-length", f"{step}", "--seed", str(sumo_seed),
                     "--no-step-log", "true", "--no-warnings", "true", "--collision.action", "warn",
                     "--collision.check-junctions", "false", "--time-to-teleport", "-1",
                     "--lanechange.duration", f"{LANE_CHANGE_DURATION_S}", "--default.speeddev", "0",
                     # every vehicle enters where placement put it, at once (placement keeps the gaps IDM-safe):
                     # a recycled vehicle is re-inserted by the next step, never left pending
                     "--insertion-checks", "none", "--random", "false"])
        edges = [segment[0] for segment in self._segments]
        if len(edges) == 1 and self._frame is None:
            self._lane0_y = float(np.mean([p[1] for p in traci.lane.getShape(f"{EDGE}_0")]))
        else:  # the network was drawn with lane 0's centre at y = 0 (or on the curved frame's reference line)
            self._lane0_y = 0.0
        for k in range(len(edges)):  # a vehicle's route: from the stretch it starts on to the road's end
            traci.route.add(f"route{k}", edges[k:])
        length, width = c.vehicle.length, c.vehicle.width
        for type_id in ("traffic", "ego"):
            traci.vehicletype.copy("DEFAULT_VEHTYPE", type_id)
            traci.vehicletype.setLength(type_id, length)
            traci.vehicletype.setWidth(type_id, width)
            traci.vehicletype.setMaxSpeed(type_id, _SPEED_LIMIT)
        fixed = [FixedVehicle(c.ego_start_lane, 0.0, c.ego_initial_speed, c.ego_free_gap_m)]
        if c.cut_in_time_s is not None:
            fixed.append(FixedVehicle(c.cut_in_lane, length + c.cut_in_gap_m, c.ego_initial_speed, CUT_IN_FREE_GAP))
        if c.n_traffic:  # nothing is placed across a lane's end (as on highway-env, where a barrier stands there)
            fixed += [FixedVehicle(lane, s_end, 0.0, 0.0) for lane, s_end in c.lane_ends]
        placed: list[Spawned] = []
        self._cut_in, self._cut_in_done = None, False
        self._cut_in_event: dict[str, float] | None = None
        if c.cut_in_time_s is not None:
            placed.append(Spawned(c.cut_in_lane, fixed[1].s, fixed[1].speed, length, width))
        placed += spawn_traffic(rng, c, fixed)
        ids = []
        for uid, vehicle in enumerate(placed):
            vid = f"t{uid}"
            self._insert(vid, "traffic", vehicle.lane, vehicle.s, vehicle.speed)
            traci.vehicle.setMaxSpeed(vid, vehicle.speed)  # its desired speed
            ids.append(uid)
        if c.cut_in_time_s is not None:
            self._cut_in = "t0"
            traci.vehicle.setLaneChangeMode(self._cut_in, 0)  # lane changes only when the script says so
            traci.vehicle.setMaxSpeed(self._cut_in, _SPEED_LIMIT)
        self._insert(EGO, "ego", c.ego_start_lane, 0.0, c.ego_initial_speed)
        traci.vehicle.setSpeedMode(EGO, 0)
        traci.vehicle.setLaneChangeMode(EGO, 0)
        self._ego = EgoPlant(c, np.array([0.0, c.ego_start_lane * c.lane_width, 0.0, c.ego_initial_speed]),
                             self.lane_map.curvature_at if self._frame is not None else None)
        traci.simulationStep()  # insert everyone where placed (moveTo below pins them)
        missing = set(f"t{u}" for u in ids) - set(traci.vehicle.getIDList())
        if missing:
            raise RuntimeError(f"SUMO did not insert {sorted(missing)}")
        n_barriers = len(self._barrier_states)
        self.traffic_ids = np.array(ids + list(range(len(ids), len(ids) + n_barriers)), dtype=int)
        self.traffic_static = np.r_[np.zeros(len(ids), dtype=bool), np.ones(n_barriers, dtype=bool)]
        self._sumo_ids = [f"t{u}" for u in ids]
        self.traffic_crashes, self._crashed, self._steps = 0, set(), 0

    def _insert(self, vid: str, type_id: str, lane: int, s: float, speed: float) -> None:
        """Insert a vehicle with its centre at ``s`` in ``lane`` (SUMO positions the front bumper)."""
        k, sumo_lane, position = self._lane_position(lane, s)
        self._sumo.vehicle.add(vid, f"route{k}", typeID=type_id, depart="now", departLane=str(sumo_lane),
                               departPos=f"{position:.6f}", departSpeed=f"{speed:.6f}")

    def _segment(self, s: float) -> int:
        """The stretch of road (``_segments``) that holds road ``s``."""
        return min(max(int(np.searchsorted([seg[2] for seg in self._segments], s, side="right")), 0),
                   len(self._segments) - 1)

    def _lane_position(self, lane: int, s: float) -> tuple[int, int, float]:
        """``(stretch, SUMO lane index, position along that lane [m])`` of the front bumper of a car centred at
        road ``s`` on ``lane``'s centre."""
        half = 0.5 * self.config.vehicle.length
        k = self._segment(s + half)
        edge, a, _, lo, _ = self._segments[k]
        if self._frame is None:
            return k, lane - lo, s + half - a
        centre = float(self.lane_map.centres[lane])
        theta = self._frame.theta_at(s)
        x, y = self._frame.to_world(np.array([s]), np.array([centre]))[0] + half * np.array([np.cos(theta),
                                                                                             np.sin(theta)])
        on_edge, position, on_lane = self._sumo.simulation.convertRoad(float(x), float(y), False, "passenger")
        if on_edge != edge or on_lane != lane - lo:
            raise RuntimeError(f"SUMO places road s = {s:.1f} m of lane {lane} on {on_edge} lane {on_lane}")
        return k, on_lane, float(position)

    @property
    def time(self) -> float:
        return self._steps / self.config.sim_frequency

    def apply_control(self, v_command: float, delta_f: float) -> None:
        self._ego.apply_control(v_command, delta_f)

    def apply_plant_input(self, accel: float, steering: float) -> tuple[float, float]:
        return self._ego.apply_plant_input(accel, steering)

    def advance(self) -> None:
        """One policy step: the ego's plant, the ego's SUMO twin moved to it, the cut-in script, SUMO's steps,
        then recycling of far-away traffic."""
        self._check_running()
        traci, c = self._sumo, self.config
        self._ego.advance()
        s, d, heading, speed = self._ego.state()
        half = 0.5 * c.vehicle.length
        if self._frame is None:
            x, y = s + half * math.cos(heading), self._lane0_y + d + half * math.sin(heading)
        else:  # the world pose of the front bumper
            heading = heading + self._frame.theta_at(s)
            x, y = self._frame.to_world(np.array([s]), np.array([d]))[0] + half * np.array([math.cos(heading),
                                                                                            math.sin(heading)])
        edge, _, _, lo, hi = self._segments[self._segment(s + half)]
        lane = min(max(int(self.lane_map.lane_of(d)), lo), hi) - lo  # a hint: keepRoute 2 puts it where it is
        traci.vehicle.moveToXY(EGO, edge, lane, float(x), float(y), 90.0 - math.degrees(heading), keepRoute=2)
        traci.vehicle.setPreviousSpeed(EGO, max(float(speed), 0.0))
        if self._cut_in is not None and not self._cut_in_done:
            self._script_cut_in(s, speed)
        if c.recycle:  # before SUMO's steps: they insert the recycled vehicles
            self._recycle()
        for _ in range(c.substeps):
            traci.simulationStep()
            self._steps += 1
            for collision in traci.simulation.getCollisions():
                for vid in (collision.collider, collision.victim):
                    if vid != EGO and EGO not in (collision.collider, collision.victim) and vid not in self._crashed:
                        self._crashed.add(vid)
                        self.traffic_crashes += 1

    # --- states ------------------------------------------------------------------------------------
    def ego_state(self) -> np.ndarray:
        return self._ego.state()

    def traffic_states(self) -> np.ndarray:
        moving = self._states(self._sumo_ids)
        return np.concatenate([moving, self._barrier_states]) if len(self._barrier_states) else moving

    def traffic_sizes(self) -> np.ndarray:
        veh = self._sumo.vehicle
        moving = np.array([[veh.getLength(vid), veh.getWidth(vid)] for vid in self._sumo_ids],
                          dtype=float).reshape(-1, 2)
        return np.concatenate([moving, self._barrier_sizes]) if len(self._barrier_sizes) else moving

    def _state(self, vid: str) -> list[float]:
        return self._states([vid])[0].tolist()

    def _states(self, vids: list[str]) -> np.ndarray:
        """(n, 4) ``[s, d, heading, speed]`` of SUMO vehicles ``vids`` (their centres; on a curved road through the
        frame, all in one call)."""
        veh = self._sumo.vehicle
        rows = []
        for vid in vids:
            x, y = veh.getPosition(vid)
            heading = math.radians(90.0 - veh.getAngle(vid))
            half = 0.5 * veh.getLength(vid)
            heading = (heading + math.pi) % (2.0 * math.pi) - math.pi
            rows.append([x - half * math.cos(heading), y - self._lane0_y - half * math.sin(heading), heading,
                         veh.getSpeed(vid)])
        states = np.array(rows, dtype=float).reshape(-1, 4)
        if self._frame is not None and len(states):  # the centres in road coordinates, headings relative to the road
            states[:, :2] = self._frame.to_road(states[:, :2])
            states[:, 2] = (states[:, 2] - self._frame.theta_at(states[:, 0]) + math.pi) % (2.0 * math.pi) - math.pi
        return states

    # --- internals ---------------------------------------------------------------------------------
    def _script_cut_in(self, ego_s: float, ego_speed: float) -> None:
        """The cut-in's decisions (:mod:`tendency.scenarios.cut_in`) as SUMO speed and lane commands."""
        c, veh, vid = self.config, self._sumo.vehicle, self._cut_in
        s, d, _, speed = self._state(vid)
        own_lane = int(self.lane_map.lane_of(d))
        ego_lane = int(self.lane_map.lane_of(self._ego.state()[1]))
        gap = s - ego_s - c.vehicle.length
        if not cut_in.may_start(self.time, gap, speed, ego_speed, c):
            # shadow the ego cut_in_gap_m ahead; SUMO keeps it safe behind its own leader
            veh.setSpeed(vid, cut_in.shadow_speed(ego_speed, gap, c))
            return
        target = cut_in.cut_in_lane(own_lane, ego_lane, c)
        states = self.traffic_states()
        others = [states[i, 0] for i, other in enumerate(self._sumo_ids) if other != vid
                  and self.lane_map.lane_of(states[i, 1]) == target]
        ego = self._ego.state()
        if self.lane_map.lane_of(ego[1]) == target:
            others.append(float(ego[0]))
        ahead = [x for x in others if x >= s]
        behind = [x for x in others if x < s]
        nearest = ([min(ahead)] if ahead else []) + ([max(behind)] if behind else [])
        # every vehicle on this backend has the default size (long vehicles run on the highway backend only)
        if not cut_in.lane_clear_alongside(s, c.vehicle.length, [(x, c.vehicle.length) for x in nearest]):
            veh.setSpeed(vid, speed)  # hold its speed until the lane is clear
            return
        veh.setSpeed(vid, -1)  # back to SUMO's car following, at the settled desired speed
        veh.setMaxSpeed(vid, max(cut_in.settled_speed(speed, c), 0.1))
        veh.changeLane(vid, target, c.duration_s)
        self._cut_in_done = True
        self._cut_in_event = {"time_s": self.time, "gap_m": float(gap), "closing_speed_mps": float(ego_speed - speed)}

    def cut_in_event(self) -> dict[str, float] | None:
        return self._cut_in_event

    def _recycle(self) -> None:
        """Move traffic far behind (or far ahead) of the ego to a free slot ahead of it (placement.free_slot).

        A recycled vehicle is removed and added anew at its slot (SUMO inserts it in the next step): ``moveTo``
        along its lane past the vehicles ahead of it kept its old leader, now behind it, and SUMO braked it to a
        standstill in the middle of the road (at 9 m/s^2, for good); in the middle of a lane change it also left
        the other lane's shadow behind, and SUMO's next step crashed the process."""
        c, veh = self.config, self._sumo.vehicle
        ego = self._ego.state()
        states = self._states(self._sumo_ids)
        for i, vid in enumerate(self._sumo_ids):
            rel = float(states[i, 0]) - float(ego[0])
            if -c.recycle_behind_m <= rel <= c.recycle_ahead_m:
                continue
            v = float(self._rng.uniform(*c.traffic_speed_range))
            occupants = self._occupants(np.delete(states, i, axis=0), ego)
            slot = free_slot(self._rng, c, occupants, v, ego[0] + c.recycle_slot_m[0], ego[0] + c.recycle_slot_m[1])
            if slot is None:  # it waits and tries again next step, with a new speed
                continue
            lane, s = slot
            veh.remove(vid)
            self._insert(vid, "traffic", lane, s, v)  # one stretch: recycling needs whole lanes
            veh.setMaxSpeed(vid, v)
            if vid == self._cut_in:  # once recycled it is ordinary traffic (SUMO's default lane changes)
                self._cut_in_done = True
            self._crashed.discard(vid)
            states[i] = (s, self.lane_map.centres[lane], 0.0, v)

    def _occupants(self, states: np.ndarray, ego: np.ndarray) -> list[list[tuple[float, float]]]:
        """Per lane, ``(s, speed)`` of every vehicle of ``states`` (rows ``[s, d, heading, speed]``) and of the ego
        that overlaps it, sorted by s."""
        c = self.config
        reach = (c.lane_width + c.vehicle.width) / 2.0
        rows = np.asarray(states, dtype=float).tolist() + [list(ego)]
        centres = self.lane_map.centres
        return [sorted((float(r[0]), float(r[3])) for r in rows if abs(r[1] - centres[j]) < reach)
                for j in range(c.n_lanes)]

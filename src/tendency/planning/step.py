"""One planner step's data, built once: the ego's start, the predicted traffic, the lead, the road.

Everything is relative to the ego's ``s`` (as in the NLP). The NLP's parameter vector is packed from it, and
the numpy checks of the failure ladder read it: the following pre-check, the exact box clearance of a plan,
the terminal stopping check against the leaders of other lanes, and the emergency plan's clearances.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from tendency.perception.scene import D, HEADING, S, SPEED, LaneMap, Scene
from tendency.perception.selection import ImpactSet, lane_membership
from tendency.planning.config import PlannerConfig
from tendency.planning.layout import Layout
from tendency.planning.results import Objective
from tendency.prediction.motion import LANE_CHANGE_MIN_LATERAL_SPEED, predict_lateral

FAR_AWAY = 300.0  # [m] behind the ego: where unused obstacle slots are parked
NO_LEADER = 1e4  # [m] ahead of the ego: where the rows of a lane without a leader are parked
# [m] In a lane that ends, the ego waits this much short of where the following distance behind the lane's end
# would let it stop (:func:`waiting_line`). The following rows hold every planned position behind the lane's
# leader whatever the plan's lateral position, so from a standstill at the following distance itself no plan
# that moves could leave the lane; a lane change out of it must fit in this run-up the part that takes the ego's
# box clear of the lane (at a crawl: about 3 m sideways).
LANE_END_RUN_UP_M = 20.0
# [m/s] at or below this speed a lane change out of a lane that ends may use the run-up (the waiting line is
# lifted for it); faster, the ego first slows at the line unless its box is already over the lane line
LANE_END_CRAWL_MPS = 2.0
WAIT_TOLERANCE_M = 0.5  # [m] how far the ego's stopping point may lie past the waiting line that still holds it


@dataclass(frozen=True)
class StepData:
    """The NLP's parameters of one step, unpacked, plus what the checks need beyond them."""

    s0: float  # [m] the ego's absolute s; every s below is relative to it
    x0: np.ndarray  # (3,) [0, d, heading] of the ego
    u_prev: np.ndarray  # (2,) [speed (>= 0), last steering]: the inputs the first increment starts from
    obstacles: np.ndarray  # (K, N_p, 3) predicted selected vehicles at steps 1..N_p; unused slots parked behind
    obstacle_size: np.ndarray  # (K, 2) [length, width] [m] of each slot's vehicle (unused slots: the default)
    circles: np.ndarray  # (K, 3) each slot's circle geometry in the NLP's rows (:func:`obstacle_circles`)
    lead_s: np.ndarray  # (N_p,) predicted s of the leader of the ego's lane (NO_LEADER without one)
    # (N_p,) the hard-stop point ``s + v^2 / (2 lead_brake_decel)`` of the nearest leader at steps 1..N_p: the
    # lane's own, or a car cutting in from a neighbouring lane once it is predicted in the lane (NO_LEADER: none)
    lead_stop: np.ndarray
    # ``lead_s`` and ``lead_stop`` as the traffic has them; the two above add the waiting line of a lane that ends
    # unless the objective's lane change may pass it (:meth:`with_objective`)
    traffic_lead_s: np.ndarray
    traffic_lead_stop: np.ndarray
    # [m, relative] the centre of a car of the ego's length standing at the waiting line before the end of the
    # ego's lane (:func:`waiting_line`); NO_LEADER where the lane does not end ahead
    wait_s: float
    # the lanes toward which a lane change may pass the waiting line: both ways at a crawl, else the side whose
    # lane line the ego's box is already over (empty: none)
    wait_lifted_toward: tuple[int, ...]
    # this objective's lane change may pass the waiting line (its plan must then take the ego over the lane line)
    waiting_lifted: bool
    objective: Objective  # the step's objective (absolute s)
    targets: np.ndarray  # (m, 3) its lane targets, relative s
    edges: tuple[float, float]  # [m] right and left road edge
    lane_d: float  # [m] centre of the ego's lane
    ego_lane: int
    lane_centres: np.ndarray  # (m,)
    lane_width: float  # [m] (mean width on a road of lanes with their own widths)
    lane_widths: np.ndarray  # (m,) [m] each lane's own width
    leader_index: np.ndarray  # (m,) each lane's nearest vehicle ahead (-1: none)
    leader_v: np.ndarray  # (m,) its speed (nan: none)
    leader_s: np.ndarray  # (m, N_p) its predicted s at steps 1..N_p (nan: none)
    # the follower in the ego's own lane, left out of the NLP (it brakes for the ego), predicted at steps 1..N_p:
    # (N_p, 3) [s relative, d, heading], or None; and its [length, width]
    own_follower: np.ndarray | None
    own_follower_size: np.ndarray
    # every vehicle behind the ego in each lane (not only the nearest: a slow car straddling the lane line can
    # hide a fast one behind it from the selection), for the check of a plan that moves in front of them
    follower_v: tuple[np.ndarray, ...]  # per lane (n_j,) their speeds along the road
    follower_front: tuple[np.ndarray, ...]  # per lane (n_j, N_p) their front bumpers' predicted s, steps 1..N_p
    target_lane: int  # the objective's heaviest lane
    p: np.ndarray  # the NLP's flat parameter vector (see :class:`~tendency.planning.layout.Layout`)
    # (K, 4) [s, d, heading, speed] now of each slot's vehicle (nan: unused slot), for predictions other than the
    # NLP's (:meth:`obstacles_predicted_otherwise`)
    slot_states: np.ndarray | None = None

    # ------------------------------------------------------------------ build
    @classmethod
    def build(cls, cfg: PlannerConfig, layout: Layout, scene: Scene, objective: Objective,
              impact: ImpactSet) -> StepData:
        L = layout
        s0 = scene.ego[S]
        lanes = scene.lane_map
        ego_lane = scene.ego_lane
        centres, widths = lanes.centres, lanes.widths
        t = cfg.dt * np.arange(1, L.N + 1)
        geo = cfg.geometry
        sizes = scene.traffic_sizes(geo.length, geo.width)
        slots, slot_size = [], np.tile([geo.length, geo.width], (L.K, 1))
        slot_vehicles: list[int] = []  # the traffic index of each filled slot, in slot order
        seen: set[int] = set()
        own_state, own_size = None, np.array([geo.length, geo.width])
        edges = road_edges(scene, cfg)
        for kind, index, states in (("front", np.asarray(impact.front_index).tolist(), impact.front_states),
                                    ("rear", np.asarray(impact.rear_index).tolist(), impact.rear_states)):
            for j in range(L.m):
                idx = int(index[j])
                # The follower in the ego's own lane is left to brake for us (IDM does): constraining against its
                # constant-velocity prediction would make the ego flee into its own leader. Only a follower
                # centred in the ego's lane, though: one centred in the next lane that merely overlaps the ego's
                # (a wide truck riding on the lane line) passes alongside, and the ego must not steer into it.
                own_follower = kind == "rear" and j == ego_lane and idx >= 0 and lanes.lane_of(states[j][D]) == ego_lane
                if own_follower:
                    own_state, own_size = states[j], sizes[idx]
                if idx < 0 or idx in seen or own_follower or (lanes.has_extents
                                                              and beyond_edges(states[j], sizes[idx], edges)):
                    slots.append(None)
                    continue
                seen.add(idx)
                slot_vehicles.append(idx)
                slots.append(states[j])

        def predict(rows: np.ndarray) -> np.ndarray:
            """(k, N_p, 3) vehicles ``rows`` (k, 4) predicted [s relative, d, heading] at steps 1..N_p (all at
            once: the elementwise arithmetic of one vehicle's prediction, a numpy call per horizon instead of
            several per vehicle)."""
            out = np.empty((rows.shape[0], L.N, 3))
            speed, heading = rows[:, SPEED], rows[:, HEADING]
            out[:, :, 0] = (rows[:, S] - s0)[:, None] + (speed * np.cos(heading))[:, None] * t
            out[:, :, 1], out[:, :, 2] = lateral_paths(rows, t, lanes, cfg.lateral_prediction, cfg)
            return out

        obst = np.empty((L.K, L.N, 3))
        obst[:] = (-FAR_AWAY, scene.ego[D], 0.0)  # unused slots parked behind
        filled = [q for q, st in enumerate(slots) if st is not None]
        slot_states = np.full((L.K, 4), np.nan)
        if filled:
            slot_states[filled] = [slots[q][:4] for q in filled]
            obst[filled] = predict(slot_states[filled])
            slot_size[filled] = sizes[slot_vehicles]
        # The following rows and checks measure centre to centre with a gap for two default-length cars: a
        # leader of another length enters them at the centre a default car with the same rear bumper would have.
        rear_shift = 0.5 * (sizes[:, 0] - geo.length)
        lead = int(impact.front_index[ego_lane])
        if lead >= 0:
            ls = impact.front_states[ego_lane]
            lead_s = ls[S] - rear_shift[lead] - s0 + ls[SPEED] * np.cos(ls[HEADING]) * t
            lead_stop = hard_stop(lead_s, ls[SPEED], cfg)
        else:
            lead_s = np.full(L.N, NO_LEADER)
            lead_stop = lead_s.copy()
        # A car of a neighbouring lane moving into the ego's lane (RSS's cut-in) is, from the step its predicted
        # box enters that lane, a leader whose hard brake the ego must be able to stop behind: its hard-stop
        # point joins the ego lane's stopping rows there (the following rows keep to the lane's own leader).
        for j in (ego_lane - 1, ego_lane + 1):
            idx = int(impact.front_index[j]) if 0 <= j < lanes.n_lanes else -1
            if idx < 0 or idx == lead:
                continue
            st = impact.front_states[j]
            toward = np.sign(centres[ego_lane] - st[D]) * st[SPEED] * np.sin(st[HEADING])
            if cfg.cut_in_lateral_speed is None or toward < cfg.cut_in_lateral_speed:
                continue
            path = predict(st[None])[0]
            half_width = box_half_extent(path[:, 2], sizes[idx, 0], sizes[idx, 1])
            enters = np.abs(path[:, 1] - centres[ego_lane]) < 0.5 * widths[ego_lane] + half_width
            if not enters.any():
                continue
            cut_in_stop = hard_stop(path[:, 0] - rear_shift[idx], st[SPEED], cfg)
            lead_stop = np.where(np.arange(L.N) >= int(np.argmax(enters)), np.minimum(lead_stop, cut_in_stop),
                                 lead_stop)
        x0 = np.array([0.0, scene.ego[D], scene.ego[HEADING]])
        u_prev = np.array([max(scene.ego[SPEED], 0.0), scene.ego_control[1]])
        # every lane's leader over the horizon, for the target-lane rows and the terminal stopping check
        leader_index = np.asarray(impact.front_index, dtype=int).copy()
        leader_v = np.full(lanes.n_lanes, np.nan)
        leader_s = np.full((lanes.n_lanes, L.N), np.nan)
        led = np.flatnonzero(leader_index >= 0)
        if led.size:  # the same arithmetic as lead_s above, every lane at once
            fs = np.asarray(impact.front_states)[led]
            leader_v[led] = fs[:, SPEED]
            leader_s[led] = ((fs[:, S] - rear_shift[leader_index[led]] - s0)[:, None]
                             + (fs[:, SPEED] * np.cos(fs[:, HEADING]))[:, None] * t)
        # every lane's followers (boxes overlapping the lane, as in the selection), predicted at constant speed
        traffic = scene.traffic
        behind = np.flatnonzero((traffic[:, S] <= s0) & (traffic[:, S] >= s0 - cfg.behind_range))
        in_lane = lane_membership(scene, geo.width)[behind]
        followers = traffic[behind]
        along = np.maximum(followers[:, SPEED] * np.cos(followers[:, HEADING]), 0.0)
        front = (followers[:, S] + 0.5 * sizes[behind, 0] - s0)[:, None] + along[:, None] * t
        follower_v = tuple(along[in_lane[:, j]] for j in range(lanes.n_lanes))
        follower_front = tuple(front[in_lane[:, j]] for j in range(lanes.n_lanes))
        circles = obstacle_circles(slot_size, cfg)
        if cfg.follower_rows and cfg.follower_brake_decel is not None:
            follower_ellipses(circles, slots, slot_size, L.m, ego_lane, x0, float(u_prev[0]), lanes, cfg)
        wait_s = waiting_line(scene, cfg)
        step = cls(s0=s0, x0=x0, u_prev=u_prev, obstacles=obst, obstacle_size=slot_size,
                   circles=circles, lead_s=lead_s, lead_stop=lead_stop,
                   traffic_lead_s=lead_s, traffic_lead_stop=lead_stop, wait_s=wait_s,
                   wait_lifted_toward=waiting_line_lifted(scene, cfg) if wait_s < NO_LEADER else (),
                   waiting_lifted=False,
                   objective=objective,
                   targets=np.empty((0, 3)), edges=edges,
                   lane_d=centres[ego_lane], ego_lane=ego_lane, lane_centres=centres,
                   lane_width=lanes.lane_width, lane_widths=np.asarray(widths, dtype=float), leader_index=leader_index, leader_v=leader_v, leader_s=leader_s,
                   own_follower=None if own_state is None else predict(own_state[None])[0], own_follower_size=own_size,
                   follower_v=follower_v, follower_front=follower_front,
                   target_lane=ego_lane, p=np.empty(0), slot_states=slot_states)
        return step.with_objective(objective, cfg)

    def with_objective(self, objective: Objective, cfg: PlannerConfig) -> StepData:
        """The same step with another objective (targets and weights), parameter vector repacked."""
        targets = objective.targets.copy()
        targets[:, 0] -= self.s0
        target = int(np.argmax(objective.weights))
        target_stop, target_lead_s, target_lead_stop = self.entered_limits(cfg, target)
        lead_s, lead_stop = self.traffic_lead_s, self.traffic_lead_stop
        side = int(np.sign(target - self.ego_lane))
        lifted = self.wait_s < NO_LEADER and side in self.wait_lifted_toward
        if self.wait_s < NO_LEADER and not lifted:  # in a lane that ends: wait short of its end
            lead_s, lead_stop = np.minimum(lead_s, self.wait_s), np.minimum(lead_stop, self.wait_s)
        p = np.concatenate([self.x0, self.u_prev, self.obstacles.ravel(), self.circles.ravel(),
                            lead_s, lead_stop, targets.ravel(), objective.weights,
                            list(self.edges), [self.lane_d], [target_stop], target_lead_s, target_lead_stop])
        return dataclasses.replace(self, objective=objective, targets=targets, target_lane=target, p=p,
                                   lead_s=lead_s, lead_stop=lead_stop, waiting_lifted=lifted)

    def entered_leaders(self, target: int | None = None) -> list[int]:
        """The lanes whose leaders the lane change toward ``target_lane`` (or ``target``) must stay behind: every
        lane after the ego's up to the target, with a leader. A change across two lanes passes through the one
        between, and its leader (the car beside the ego, perhaps, about to brake) is the nearest car ahead there."""
        lane, ego = self.target_lane if target is None else target, self.ego_lane
        if lane == ego:
            return []
        step = 1 if lane > ego else -1
        return [j for j in range(ego + step, lane + step, step) if int(self.leader_index[j]) >= 0]

    def entered_limits(self, cfg: PlannerConfig, target: int | None = None) -> tuple[float, np.ndarray, np.ndarray]:
        """The NLP's lane-change parameters for :meth:`entered_leaders` (toward ``target``, default
        ``target_lane``), the nearest of them at every step: the stopping limit at the horizon's end
        (:meth:`stop_limit`), (N_p,) the leaders' predicted s, and (N_p,) their hard-stop points
        (``s + v^2 / (2 lead_brake_decel)``); parked far ahead without one."""
        far = np.full(self.lead_s.shape, NO_LEADER)
        lanes = self.entered_leaders(target)
        if not lanes:
            return NO_LEADER, far, far.copy()
        lead_s = np.min([self.leader_s[j] for j in lanes], axis=0)
        lead_stop = np.min([hard_stop(self.leader_s[j], self.leader_v[j], cfg) for j in lanes], axis=0)
        return min(self.stop_limit(j, cfg) for j in lanes), lead_s, lead_stop

    @property
    def leader_s_end(self) -> np.ndarray:
        """(m,) each lane's leader's predicted s at the end of the horizon (nan: none)."""
        return self.leader_s[:, -1]

    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.p)))

    def obstacles_predicted_otherwise(self, lanes: LaneMap, cfg: PlannerConfig) -> np.ndarray | None:
        """``obstacles`` (K, N_p, 3) with every slot whose car moves sideways (at least
        ``LANE_CHANGE_MIN_LATERAL_SPEED``) predicted by the lateral model ``cfg.lateral_prediction`` is not: a car
        cutting across either keeps its velocity or settles on the lane it moves into, and the two part where it
        stops. None where no selected car moves sideways (the two agree) or the slots' states are not kept."""
        if self.slot_states is None:
            return None
        rows = self.slot_states
        with np.errstate(invalid="ignore"):
            moving = np.flatnonzero(np.abs(rows[:, SPEED] * np.sin(rows[:, HEADING])) >= LANE_CHANGE_MIN_LATERAL_SPEED)
        if not moving.size:
            return None
        other = "lane-change" if cfg.lateral_prediction == "constant-velocity" else "constant-velocity"
        t = cfg.dt * np.arange(1, self.obstacles.shape[1] + 1)
        out = self.obstacles.copy()
        out[moving, :, 1], out[moving, :, 2] = lateral_paths(rows[moving], t, lanes, other, cfg)
        return out

    def stop_limit(self, lane: int, cfg: PlannerConfig, ends_at: float = -np.inf) -> float:
        """[m, relative] how far the ego's stopping point ``s_N + v_N^2 / (2 a)`` may lie at the horizon's end
        to stop ``d_s`` behind ``lane``'s leader even if it brakes at ``lead_brake_decel``; ``NO_LEADER``
        when the lane has none, or when a plan ending at ``ends_at`` has passed it."""
        if int(self.leader_index[lane]) < 0:
            return NO_LEADER
        lead_s = float(self.leader_s_end[lane])
        if ends_at >= lead_s + cfg.geometry.length:
            return NO_LEADER
        return hard_stop(lead_s, self.leader_v[lane], cfg) - (cfg.safety_distance + cfg.geometry.length)



def lateral_paths(rows: np.ndarray, t: np.ndarray, lanes: LaneMap, model: str, cfg: PlannerConfig
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(k, N_p) ``d`` (clipped to the road's edges) and heading at times ``t`` of the cars ``rows`` (k, 4) under the
    lateral prediction ``model`` (prediction/motion.py); constant velocity for every row at once (the elementwise
    arithmetic of :func:`~tendency.prediction.motion.constant_velocity_lateral`)."""
    if model == "constant-velocity":
        d = rows[:, D, None] + (rows[:, SPEED] * np.sin(rows[:, HEADING]))[:, None] * t
        heading = np.broadcast_to(rows[:, HEADING, None], d.shape)
    else:
        d, heading = np.empty((rows.shape[0], t.size)), np.empty((rows.shape[0], t.size))
        for q, st in enumerate(rows):
            d[q], heading[q] = predict_lateral(st, t, lanes, model, time_constant_s=cfg.lane_change_time_constant_s)
    return np.clip(d, lanes.right_edge, lanes.left_edge), heading

def waiting_line(scene: Scene, cfg: PlannerConfig) -> float:
    """[m, relative] where the ego waits in a lane that ends ahead: the following rows' leader (a standing car of
    the ego's length, its centre) whose rear is ``LANE_END_RUN_UP_M`` short of the lane's end. NO_LEADER where the
    ego's lane does not end ahead, or where braking at the rate limit (the NLP's terminal stopping row) would not
    stop it the following distance short of the line (it is past it, or was let go faster; the lane's end is still
    closed by its barrier). The line is fixed on the road: one that moved on with the ego would never be reached."""
    lanes = scene.lane_map
    if not lanes.has_extents:
        return NO_LEADER
    end = lanes.lane_extent(scene.ego_lane)[1] - float(scene.ego[S])
    if not np.isfinite(end) or end <= 0.0:
        return NO_LEADER
    geo = cfg.geometry
    speed = max(float(scene.ego[SPEED]), 0.0)
    stops_at = 0.5 * geo.length + speed**2 / (2.0 * cfg.accel_rate) + cfg.safety_distance
    rear = end - LANE_END_RUN_UP_M
    return NO_LEADER if rear < stops_at - WAIT_TOLERANCE_M else rear + 0.5 * geo.length


def waiting_line_lifted(scene: Scene, cfg: PlannerConfig) -> tuple[int, ...]:
    """The directions (-1 right, +1 left) in which a lane change may pass the :func:`waiting_line`: both once
    the ego is at the line (its front within the following distance of it, or beyond) or at
    ``LANE_END_CRAWL_MPS`` or slower, else the side whose lane line the ego's box is over (none: it slows
    for the line first, so that a change it cannot make in time leaves it waiting with room to leave)."""
    lanes, lane, geo = scene.lane_map, scene.ego_lane, cfg.geometry
    end = lanes.lane_extent(lane)[1] - float(scene.ego[S])
    at_line = 0.5 * geo.length + cfg.safety_distance >= end - LANE_END_RUN_UP_M - 1.0
    if at_line or max(float(scene.ego[SPEED]), 0.0) <= LANE_END_CRAWL_MPS:
        return (-1, 1)
    offset = float(scene.ego[D]) - float(lanes.centres[lane])
    over = past_lane_line(abs(offset), float(scene.ego[HEADING]), float(lanes.widths[lane]), geo) > 0.0
    return (int(np.sign(offset)),) if over and offset != 0.0 else ()


STANDING_MPS = 0.1  # [m/s] an obstacle this slow is a standing one


def beyond_edges(state: np.ndarray, size: np.ndarray, edges: tuple[float, float]) -> bool:
    """A standing obstacle wholly outside the plan's road edges (the barrier across a lane that ends, once the
    ego is clear of that lane: :func:`road_edges` leaves the lane out; asked only on such roads): the edge rows
    keep the ego's box from it, so it takes no obstacle slot. Its circle rows would only add a conservative margin
    (the circles reach 0.7 m past the boxes beside a barrier) that a standing ego a little off its lane's centre
    can break with no plan to mend it: the ego stood beside the barrier to the end of the episode."""
    if abs(float(state[SPEED])) > STANDING_MPS:
        return False
    half = float(box_half_extent(float(state[HEADING]), float(size[0]), float(size[1])))
    d = float(state[D])
    return d + half <= edges[0] or d - half >= edges[1]


def hard_stop(s, speed: float, cfg: PlannerConfig):
    """[m] where a leader at ``s`` (scalar or per step) moving at ``speed`` stops if it brakes at
    ``lead_brake_decel`` (the stopping rows' assumption); a negative speed counts as standing."""
    return s + max(float(speed), 0.0) ** 2 / (2 * cfg.lead_brake_decel)


def box_half_extent(heading, length: float, width: float) -> np.ndarray:
    """[m] half the sideways extent of a ``length`` x ``width`` box at ``heading`` [rad] (scalar or array)
    relative to the road."""
    return 0.5 * length * np.abs(np.sin(heading)) + 0.5 * width * np.cos(heading)


def lateral_half_extent(heading, geo) -> np.ndarray:
    """[m] half the sideways extent of the ego's box at ``heading`` [rad] (scalar or array) relative to the road."""
    return box_half_extent(heading, geo.length, geo.width)


def past_lane_line(toward: float, heading: float, lane_width: float, geo) -> float:
    """[m] how far the ego's box, its centre ``toward`` [m] off its lane's centre toward one side, at ``heading``,
    reaches past that side's lane line (> 0: the box is over the line)."""
    return toward + float(lateral_half_extent(heading, geo)) - 0.5 * lane_width


def road_edges(scene: Scene, cfg: PlannerConfig) -> tuple[float, float]:
    """Right and left road edge [m] of this step's plan: the road's, less an outer lane that ends (or has not
    begun) within the horizon's reach when the ego is clear of it (``LaneMap.drivable_edges``)."""
    lanes = scene.lane_map
    if not lanes.has_extents:
        return (lanes.right_edge, lanes.left_edge)
    geo = cfg.geometry
    half = float(lateral_half_extent(float(scene.ego[HEADING]), geo))
    s0, d0 = float(scene.ego[S]), float(scene.ego[D])
    reach = cfg.max_speed * cfg.horizon * cfg.dt + geo.length
    return lanes.drivable_edges(s0 - geo.length, s0 + reach, d0 - half, d0 + half, margin=cfg.road_margin)


def obstacle_circles(sizes: np.ndarray, cfg: PlannerConfig) -> np.ndarray:
    """(K, 3) per obstacle slot ``[circle offset, along, scale]`` of the NLP's circle rows (see nlp.py).

    Each vehicle is covered by two circles at +-length/4 (paper Eq. 24), generalised to ellipses so a long
    vehicle does not grow wide: the ellipse through the corners of each half of the box has the lateral
    semi-axis ``b = hypot(w/2, min(l/4, l_ego/4))`` (for the ego's own size the paper's circle radius R, and
    the ellipse is that circle) and the longitudinal one ``a = (l/4) / sqrt(1 - (w/2b)^2)``. Against an ego
    circle of radius R_e the pair's centres must keep the ellipse with semi-axes ``a + R_e + margin_along``
    and ``b + R_e + margin``: written as today's circle rows, ``scale * ((along * ds)^2 + dd^2) >= r_min^2``
    with ``along = (b + R_e + margin) / (a + R_e + margin_along)`` and ``scale = r_min^2 / (b + R_e +
    margin)^2``, which are exactly the shared constants (``scale = 1``) for a vehicle of the ego's size.
    For a 16 m x 2.5 m truck: a = 5.66 m, b = 1.77 m, 3.47 m lateral centre distance (3.30 for a car).
    """
    geo = cfg.geometry
    sizes = np.asarray(sizes, dtype=float).reshape(-1, 2)
    length, width = sizes[:, 0], sizes[:, 1]
    r_ego = geo.circle_radius
    r_min = 2.0 * r_ego + cfg.collision_margin
    default = (length == geo.length) & (width == geo.width)
    # the ego's own size takes the shared constants bit for bit (hypot and sqrt round differently)
    shared = (geo.circle_offset, r_min / (2.0 * r_ego + cfg.collision_margin_along), 1.0)
    if default.all():  # every slot a car of the ego's size (most steps): no ellipse to fit
        return np.tile(shared, (sizes.shape[0], 1))
    quarter, half_width = length / 4.0, width / 2.0
    b = np.hypot(half_width, np.minimum(quarter, geo.length / 4.0))
    a = quarter / np.sqrt(1.0 - (half_width / b) ** 2)
    r_lat = r_ego + b + cfg.collision_margin
    along = r_lat / (r_ego + a + cfg.collision_margin_along)
    along[default] = shared[1]
    scale = np.where(default, shared[2], (r_min / r_lat) ** 2)
    offset = np.where(default, shared[0], quarter)
    return np.stack([offset, along, scale], axis=1)


def follower_ellipses(circles: np.ndarray, slots: list, slot_size: np.ndarray, m: int, ego_lane: int,
                      x0: np.ndarray, v_ego: float, lanes, cfg: PlannerConfig) -> None:
    """The follower rule (:func:`~tendency.planning.checks.follower_conflict`) as rows of the NLP, in place on
    ``circles``: the car behind in each other lane (its rear slot, ``slots[m + j]``) gets its ellipse stretched
    along the road so that the ego, wherever it would share that lane with it, keeps the distance the rule asks
    of a car braking at ``follower_brake_decel`` behind an ego braking at the rate limit:
    ``v_f^2 / (2 b_f) + follower_gap - v^2 / (2 a)`` bumper to bumper (the ego's speed now for ``v``), from the
    first step its box overlaps the lane (further in, the ellipse asks for more; once the ego is in the lane the
    car is its own follower, which the NLP leaves out). A lane apart the rows hold at any distance along the road,
    so the plan stays out of the lane until it can enter it, rather than being turned down after the solve and
    solved again in its lane. A lane the ego's box overlaps now is left as it is (so is the check). The check
    stays, for the ego's planned speeds and every car behind."""
    geo = cfg.geometry
    r_min = 2.0 * geo.circle_radius + cfg.collision_margin
    half_now = float(lateral_half_extent(float(x0[2]), geo))
    ego_stop = v_ego**2 / (2.0 * cfg.accel_rate)
    for j in range(m):
        q = m + j  # the rear slots follow the m front ones
        st = slots[q]
        # the ego's centre this far beside the lane's: its box begins to overlap the lane
        beside = 0.5 * float(lanes.widths[j]) + half_now
        if j == ego_lane or st is None or abs(float(x0[1]) - float(lanes.centres[j])) < beside:
            continue
        v_f = max(float(st[SPEED]) * float(np.cos(st[HEADING])), 0.0)
        bumper = v_f**2 / (2.0 * cfg.follower_brake_decel) + cfg.follower_gap - ego_stop
        # centre to centre, then between the nearest circles (the ego's rear one, the follower's front one)
        pair = bumper + 0.5 * (geo.length + float(slot_size[q, 0])) - geo.circle_offset - float(circles[q, 0])
        _, along, scale = circles[q]
        # the rule holds from the first step the ego's box overlaps the lane: there, its centre ``beside`` the
        # follower's, the stretched row must ask for the whole distance
        reach = r_min**2 / scale - beside**2
        wanted = np.sqrt(reach) / pair if pair > 0.0 and reach > 0.0 else along
        circles[q, 1] = min(along, wanted)


def two_circle_clearance(ego: np.ndarray, other: np.ndarray, offset: float, radius: float) -> np.ndarray:
    """Smallest circle-pair distance minus ``2R`` between two vehicles ``[s, d, heading]`` (broadcasts).

    Negative means the two-circle model reports a conflict. Unlike the centre distance of paper Eq. 23,
    this sees two cars overlapping lengthwise.
    """
    ego, other = np.asarray(ego, float), np.asarray(other, float)

    def circles(v):
        c, s_ = np.cos(v[..., 2]), np.sin(v[..., 2])
        return [(v[..., 0] + k * offset * c, v[..., 1] + k * offset * s_) for k in (1.0, -1.0)]

    dists = [np.hypot(es - os_, ed - od) for es, ed in circles(ego) for os_, od in circles(other)]
    return np.min(np.stack(dists), axis=0) - 2.0 * radius

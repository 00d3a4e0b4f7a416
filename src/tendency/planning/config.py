"""Planner settings: horizons, limits, constraint margins and cost weights, with units."""
from __future__ import annotations

from dataclasses import dataclass, field

from tendency.geometry import VehicleGeometry
from tendency.prediction.idm import IdmParams
from tendency.prediction.motion import LATERAL_PREDICTIONS
from tendency.validation import Bound, check_fields, check_vehicle, count, non_negative, positive, register

LANE_GOALS = ("reach", "interaction")
# share of ``step_budget_ms`` each NLP rung may use (nominal, retry, relaxed); the rest is kept for the emergency
# plan, the checks and one solver iteration of overshoot (the solver looks at the clock between iterations)
STEP_BUDGET_SHARES = (0.4, 0.15, 0.25)
CODEGEN = ("none", "jit")
SOLVERS = ("ipopt", "sqp")
BUDGET_CLOCKS = ("cpu", "wall")
STOPPING_ROWS = ("terminal", "every-step")
# The safety envelope: settings a deployment chooses, never a trained model. A checkpoint's recorded planner
# settings (the cost weights and lane choice its policy was trained through) apply when it drives, except these,
# which come from the defaults or the run's own ``planner:`` section (tendency.learning.policy).
SAFETY_ENVELOPE = ("stopping_rows", "lead_brake_decel", "emergency_decel", "emergency_steer_rate", "collision_margin",
                   "collision_margin_along", "relaxed_min_clearance", "relaxed_min_stop_gap", "follower_brake_decel",
                   "follower_gap", "road_margin", "cut_in_lateral_speed", "track_hold_s")


@dataclass(frozen=True)
class CostWeights:
    """Weights of the NMPC cost (paper Eq. 18). Channels are normalised so the weights are comparable."""

    terminal: float = 10.0  # q: total weight of the lane terminal targets (shared out by the tendency)
    terminal_scale_s: float = 5.0  # [m] longitudinal error that costs as much as ...
    terminal_scale_d: float = 0.7  # [m] ... this lateral error and ...
    terminal_scale_heading: float = 0.1  # [rad] ... this heading error
    obstacle: float = 10.0  # R: weight of sum (1 / dist^2)^2 over selected vehicles and horizon (50 pushed the ego off its lane centre when passing; docs/design.md)
    input: float = 0.01  # R_u (paper Table), on [v / v_max, delta / delta_max]
    input_rate: float = 0.2  # R_du (paper Table), on increments normalised by their limits
    heading: float = 1.0  # small stage cost on (heading / 0.1 rad)^2 / N_p, damps lateral weaving
    tendency_sigma: float = 0.3  # sigma [lanes] of the Gaussian that turns the tendency into lane weights
    lane_commitment: float = 0.1  # [lanes] hysteresis of the committed lane (0: the paper's continuous weights; docs/design.md)
    lane_commitment_hold_s: float = 2.0  # [s] a new committed lane is kept at least this long (no lane-line dithering)
    follow_slack: float = 1e4  # L1 penalty [1/m] of the relaxed following constraint (failure ladder rung 2)
    collision_slack: float = 1e5  # L1 penalty [1/m^2] of relaxed circle constraints (rung 2)
    relaxed_lane_keeping: float = 10.0  # rung 2 only: pull toward the ego's lane centre (yield rather than swerve)


@dataclass(frozen=True)
class PlannerConfig:
    horizon: int = 30  # N_p [steps]
    control_horizon: int = 15  # N_c [steps]; inputs after N_c are held
    dt: float = 0.1  # [s]
    geometry: VehicleGeometry = field(default_factory=VehicleGeometry)
    max_speed: float = 20.0  # upper bound of the speed input [m/s]
    max_steer: float = 0.5  # |delta_f| bound [rad]
    max_heading: float = 0.6  # |heading| bound relative to the road [rad]
    accel_rate: float = 3.0  # |dv/dt| limit [m/s^2]: the paper's +-3 read as a rate
    steer_rate: float = 0.388  # |d delta_f / dt| limit [rad/s]: the paper's +-0.388 read as a rate
    emergency_decel: float = 6.0  # braking of the emergency plan [m/s^2]
    emergency_steer_rate: float = 0.776  # steering rate the emergency plan may use [rad/s] (twice the normal)
    safety_distance: float = 5.0  # d_s [m], bumper to bumper, to the front vehicle of the ego's lane
    # [m/s^2] the hardest braking any leader is assumed capable of (the RSS-style worst case: a car's emergency
    # brake on dry asphalt); the stopping rows keep the ego able to stop behind a leader braking this hard
    lead_brake_decel: float = 9.0
    # Where the ego must be able to stop behind the leader of its lane (docs/design.md, "Stopping rows"):
    # "every-step" (the default) = at every step of the plan, braking at emergency_decel behind a leader braking at
    # lead_brake_decel, and at the end of the plan braking at accel_rate (responsibility-sensitive-safety style: the
    # emergency plan can always stop); "terminal" = at the end of the plan only (the paper's reading; leaders
    # braking harder than the assumption between two plans can then be hit: docs/stress.md)
    stopping_rows: str = "every-step"
    collision_margin: float = 0.1  # [m] added to 2R in the two-circle constraint, sideways
    collision_margin_along: float = 0.8  # [m] added to 2R along the road (anisotropic margin, see nmpc.py)
    relaxed_min_clearance: float = 0.3  # [m] exact box distance a relaxed (rung 2) plan must keep
    # [m] a relaxed (rung 2) plan that gives up some of the following distance must keep, at every step, the
    # ego able to stop (emergency_decel) this far behind the leader's hard stop (lead_brake_decel), bumper to
    # bumper; None: no such check. Otherwise the emergency plan, which brakes harder than the NLP may,
    # answers (docs/design.md, "What the relaxed rung may give up")
    relaxed_min_stop_gap: float | None = 1.0
    # a plan moving into another lane ahead of that lane's followers must leave them room to stop behind the
    # ego braking at this rate [m/s^2] (MOBIL's safe braking; checks.follower_conflict; None: no check) ...
    follower_brake_decel: float | None = 4.0
    follower_gap: float = 2.0  # [m] ... this far behind the ego's rear bumper
    # ... and the NLP's ellipse of the car behind in each other lane is stretched along the road to that distance
    # (step.follower_ellipses), so plans keep the rule instead of being turned down and solved again in the lane
    follower_rows: bool = True
    # [m/s] a car of a neighbouring lane moving sideways toward the ego's lane faster than this, and predicted
    # (lateral_prediction) in it within the horizon, is a leader for the stopping rows from the step it enters
    # (RSS's cut-in: StepData.lead_stop); None: only the lane's own leader
    cut_in_lateral_speed: float | None = 0.5
    # [s] object permanence: a vehicle seen within this long that is missing from the scene (a perception dropout,
    # an occlusion) stays in the planner's scene, predicted at constant velocity from where it was last seen
    # (planning/tracks.py); 0: plan on each step's scene alone
    track_hold_s: float = 0.5
    road_margin: float = 0.1  # [m] between the ego's box and the road edge
    desired_speed: float = 15.0  # v0 of the interaction model [m/s]
    idm: IdmParams = field(default_factory=IdmParams)
    # How far ahead each lane's terminal target lies (docs/design.md, "Lane goals"): "interaction" = the IDM
    # roll-out's end (paper Algorithm 1, s0 + v T behind the leader); "reach" = as far as the free road and the
    # following constraint behind the leader's predicted position allow, never short of the IDM roll-out.
    lane_goal: str = "reach"
    weights: CostWeights = field(default_factory=CostWeights)
    transcription: str = "multiple"  # "multiple" shooting (states are variables) or "single" (inputs only)
    # solver of the NLP rungs: "sqp" = Gauss-Newton SQP with daqp QPs (planning/sqp.py; single shooting,
    # whatever ``transcription`` says; the relaxed rung's soft rows as an exact L1 penalty; ~3.5x faster per
    # step than IPOPT), or "ipopt" (CasADi's IPOPT with MUMPS, ``transcription`` as set; docs/design.md,
    # "The Gauss-Newton SQP")
    solver: str = "sqp"
    hot_start: bool = True  # warm start from the shifted plan / interaction model with dual warm start
    # detect an actuator delay from the applied control the vehicle reports and plan from the state the commands
    # still in flight bring about (planning/latency.py); without a delay it changes nothing
    latency_compensation: bool = True
    # "jit": IPOPT evaluates the problem's functions from generated C, compiled once and cached
    # (planning/codegen.py); falls back to "none" (CasADi's virtual machine) with a warning where no compiler works
    codegen: str = "none"
    # IPOPT iteration caps per rung (caps on iterations, not on time, keep runs reproducible)
    max_iter: int = 50  # nominal: a hot-started solve takes ~2-5
    max_iter_retry: int = 25  # retry from the other hot start
    max_iter_relaxed: int = 40  # relaxed problem
    # The most work one step's NLP rungs may do together, in nominal SQP iterations (docs/design.md, "Bounded worst
    # case"): each SQP iteration and each QP it solves counts by its cost, the QP's daqp iterations included
    # (sqp.ITERATION_WORK, qp.SolveWork), so the step's time is bounded by a count and runs stay reproducible bit for
    # bit (no clock is read). The nominal rung may use all but ``step_iterations_reserve``, each later rung what is
    # left; an SQP rung with nothing left is handed its hot start with no iteration (IPOPT's rung is skipped), and
    # an SQP stopped by the budget or a cap at a point that meets every hard row returns that point; either plan
    # then goes through every check of a solution, or the emergency plan answers. None: each rung's own cap alone
    step_iterations: int | None = 16
    step_iterations_reserve: int = 6  # [iterations] of the step's, kept for the rungs after the nominal one
    tol: float = 1e-4
    # Worst-case time budget of one step [ms] (docs/design.md, "Bounded worst case"). None: iteration caps only,
    # so runs are reproducible bit for bit; set, each NLP rung's solver stops at its share of the budget
    # (STEP_BUDGET_SHARES), a rung whose share no longer fits is skipped for the emergency plan, and the step's
    # failures say "time budget" wherever it fired
    step_budget_ms: float | None = None
    # the budget's clock: "wall" = elapsed time (a deadline), "cpu" = this process's CPU time (time slices given
    # to other processes do not count; contention for a shared core still does)
    step_budget_clock: str = "wall"
    # How the selected traffic moves sideways over the horizon (prediction/motion.py): "constant-velocity", or
    # "lane-change" = a car moving sideways settles on the centre of the lane it moves into
    lateral_prediction: str = "constant-velocity"
    lane_change_time_constant_s: float = 0.5  # [s] T of the "lane-change" prediction's decaying lateral offset
    ahead_range: float = 200.0  # sensing range for the potential-impact selection [m]
    behind_range: float = 100.0

    def __post_init__(self) -> None:
        from tendency.errors import ConfigError

        check_fields(self, "planner")
        check_vehicle(self.geometry, "planner.geometry")
        if self.lane_goal not in LANE_GOALS:
            raise ConfigError(f"planner.lane_goal: '{self.lane_goal}'; allowed: {', '.join(LANE_GOALS)}")
        if self.lateral_prediction not in LATERAL_PREDICTIONS:
            raise ConfigError(f"planner.lateral_prediction: '{self.lateral_prediction}'; "
                              f"allowed: {', '.join(LATERAL_PREDICTIONS)}")
        if self.transcription not in ("multiple", "single"):
            raise ConfigError(f"planner.transcription: '{self.transcription}'; allowed: multiple, single")
        if self.solver not in SOLVERS:
            raise ConfigError(f"planner.solver: '{self.solver}'; allowed: {', '.join(SOLVERS)}")
        if self.codegen not in CODEGEN:
            raise ConfigError(f"planner.codegen: '{self.codegen}'; allowed: {', '.join(CODEGEN)}")
        if not 1 <= self.control_horizon <= self.horizon:
            raise ConfigError(f"planner.control_horizon: must be in [1, horizon={self.horizon}], got {self.control_horizon}")
        if not 0 <= self.collision_margin <= self.collision_margin_along:
            raise ConfigError(f"planner.collision_margin_along: must be >= collision_margin={self.collision_margin} "
                              f">= 0, got {self.collision_margin_along}")
        if self.stopping_rows not in STOPPING_ROWS:
            raise ConfigError(f"planner.stopping_rows: '{self.stopping_rows}'; allowed: {', '.join(STOPPING_ROWS)}")
        if self.step_iterations is not None and self.step_iterations_reserve >= self.step_iterations:
            raise ConfigError(f"planner.step_iterations_reserve: must be below step_iterations={self.step_iterations}, "
                              f"got {self.step_iterations_reserve}")
        if self.step_budget_clock not in BUDGET_CLOCKS:
            raise ConfigError(f"planner.step_budget_clock: '{self.step_budget_clock}'; allowed: {', '.join(BUDGET_CLOCKS)}")


# Bounds of every numeric setting (tendency.validation); the rules between fields are in __post_init__.
register(CostWeights, {
    "terminal": positive(),  # without it the plan has no goal
    "terminal_scale_s": positive("m"),  # the scales divide the errors
    "terminal_scale_d": positive("m"),
    "terminal_scale_heading": positive("rad"),
    "obstacle": non_negative(),
    "input": non_negative(),
    "input_rate": non_negative(),
    "heading": non_negative(),
    "tendency_sigma": positive("lanes"),
    "lane_commitment": Bound(ge=0, lt=0.5, unit="lanes"),
    "lane_commitment_hold_s": non_negative("s"),
    "follow_slack": positive("1/m"),  # a free slack would make the relaxed rows no constraint at all
    "collision_slack": positive("1/m^2"),
    "relaxed_lane_keeping": non_negative(),
})
register(PlannerConfig, {
    "horizon": count(1, 200, "steps"),  # the NLP's size grows with it
    "control_horizon": count(1, 200, "steps"),
    "dt": Bound(gt=0, le=1, unit="s"),
    "max_speed": Bound(gt=0, le=100, unit="m/s"),
    "max_steer": Bound(gt=0, lt=1.5708, unit="rad"),
    "max_heading": Bound(gt=0, lt=1.5708, unit="rad"),
    "accel_rate": positive("m/s^2"),
    "steer_rate": positive("rad/s"),
    "emergency_decel": positive("m/s^2"),
    "emergency_steer_rate": positive("rad/s"),
    "safety_distance": positive("m"),
    "lead_brake_decel": positive("m/s^2"),
    "collision_margin": non_negative("m"),
    "collision_margin_along": non_negative("m"),
    "relaxed_min_clearance": non_negative("m"),
    "relaxed_min_stop_gap": non_negative("m", optional=True, null_means="no check"),
    "follower_brake_decel": positive("m/s^2", optional=True, null_means="no check"),
    "follower_gap": non_negative("m"),
    "cut_in_lateral_speed": non_negative("m/s", optional=True, null_means="only the lane's own leader"),
    "track_hold_s": Bound(ge=0, le=5, unit="s"),
    "road_margin": non_negative("m"),
    "desired_speed": Bound(gt=0, le=100, unit="m/s"),
    "max_iter": count(1, 10_000),
    "max_iter_retry": count(1, 10_000),
    "max_iter_relaxed": count(1, 10_000),
    "step_iterations": count(1, 10_000, optional=True, null_means="each rung's own cap alone"),
    "step_iterations_reserve": count(0, 10_000),
    "tol": positive(),
    "step_budget_ms": positive("ms", optional=True, null_means="no budget"),
    "lane_change_time_constant_s": positive("s"),
    "ahead_range": positive("m"),
    "behind_range": positive("m"),
})

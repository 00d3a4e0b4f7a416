"""The named scenarios, their variants, and ``make_scenario``."""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from tendency.errors import ConfigError
from tendency.scenarios.config import ScenarioConfig, coerce_fields
from tendency.scenarios.env import DrivingEnv

PAPER_N_TRAFFIC = 16  # vehicles of the `paper` variant of dense-highway (calibration: docs/scenarios.md)


@dataclass(frozen=True)
class ScenarioSpec:
    """A named scenario: what it is, its variants and its gymnasium id.

    The first variant is the one used when none is named: ``"default"`` (what a run asks for when it gives
    no ``--variant``) stands for it. ``settings[variant]`` are the ``ScenarioConfig`` fields that differ
    from the dataclass defaults. ``simulators`` are the backends the scenario runs on, the first the default.
    """

    name: str
    description: str
    variants: tuple[str, ...]
    env_id: str
    settings: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    simulators: tuple[str, ...] = ("highway",)

    def resolve_variant(self, variant: str = "default") -> str:
        """The variant's own name (``"default"`` is the first variant); an unknown one raises ``ConfigError``."""
        if variant == "default" and variant not in self.variants:
            return self.variants[0]
        if variant not in self.variants:
            raise ConfigError(f"unknown variant {variant!r} of scenario {self.name!r}; "
                              f"allowed: {', '.join(self.variants)}")
        return variant

    def config(self, variant: str = "default", **overrides: Any) -> ScenarioConfig:
        """The resolved config of one variant, with ``overrides`` applied (a replay's road and episode read
        from its scenario file, :func:`~tendency.scenarios.replay.replay_config`)."""
        variant = self.resolve_variant(variant)
        values = {"simulator": self.simulators[0], **self.settings.get(variant, {}), **coerce_fields(overrides),
                  "name": self.name, "variant": variant}
        if values["simulator"] not in self.simulators:
            raise ConfigError(f"--simulator: '{values['simulator']}' does not run {self.name}; "
                              f"allowed: {', '.join(self.simulators)}")
        return with_recorded_road(ScenarioConfig(**values))


def with_recorded_road(config: ScenarioConfig) -> ScenarioConfig:
    """A replay's config completed from its scenario file, an interactive scenario's from its folder, a stock
    highway-env environment's from its default config (:func:`~tendency.scenarios.stock_highway.stock_config`);
    any other config unchanged."""
    if config.simulator == "highway-env":
        from tendency.scenarios.stock_highway import stock_config

        return stock_config(config)
    if config.simulator == "interactive":
        from tendency.scenarios.interactive import interactive_config

        return interactive_config(config)
    if config.simulator != "replay":
        return config
    from tendency.scenarios.replay import replay_config

    return replay_config(config)


# Static obstacles: rows (s [m], closed lanes). Every row leaves a lane open and rows are >= 50 m apart,
# so a car at 10 m/s has ~5 s to change lane between rows; the blocked variant closes all three lanes.
_WEAVE_ROWS = ((60.0, (1,)), (110.0, (1, 2)), (165.0, (0,)))
_BLOCKED_ROWS = ((60.0, (1,)), (120.0, (0, 1, 2)))
# The paper's traffic (Section VI): generated within 180 m ahead of the ego (and a little behind), desired
# speeds 6-12 m/s, never re-spawned, so a good driver overtakes all of it. The vehicle count is calibrated on
# the MPC baseline against the paper's 8.93 +- 1.74 m/s (docs/scenarios.md, "Calibration").
_PAPER_TRAFFIC = dict(recycle=False, n_traffic=PAPER_N_TRAFFIC)
_STATIC = dict(route_length=250.0, n_traffic=0, recycle=False, obstacle_jitter_m=2.0)



def s_bends(radius_m: float, start_m: float = 100.0, arc_m: float = 250.0, transition_m: float = 60.0,
            end_m: float = 2500.0) -> tuple[tuple[float, float], ...]:
    """Curvature breakpoints of a road that runs straight for ``start_m``, then bends left and right in turn:
    arcs of ``radius_m`` and ``arc_m`` joined by clothoids (curvature linear in s) of ``transition_m`` into
    and out of each (``2 transition_m`` from one bend into the other), straight again from ``end_m``."""
    kappa = 1.0 / radius_m
    knots, s, sign = [(0.0, 0.0), (start_m, 0.0)], start_m + transition_m, 1.0
    while s + arc_m < end_m:
        knots += [(s, sign * kappa), (s + arc_m, sign * kappa)]
        s, sign = s + arc_m + 2.0 * transition_m, -sign
    knots.append((knots[-1][0] + transition_m, 0.0))
    return tuple(knots)


CURVE_RADII_M = {"r250": 250.0, "r500": 500.0, "r1000": 1000.0}  # curved-highway's variants, sharpest first
RAMP_END_M = 220.0  # [m] where on-ramp's acceleration lane ends (it joins the main road at -60 m)
DROP_END_M = 300.0  # [m] where lane-drop's right lane ends
# The paper's traffic density on a road of another lane count: its 16 vehicles per 3 lanes.
_PAPER_PER_LANE = PAPER_N_TRAFFIC / 3.0
_ON_RAMP = dict(n_lanes=4, recycle=False, n_traffic=round(4 * _PAPER_PER_LANE),
                lane_starts=((0, -60.0),), lane_ends=((0, RAMP_END_M),))

SCENARIOS: dict[str, ScenarioSpec] = {
    spec.name: spec
    for spec in (
        ScenarioSpec(
            name="dense-highway",
            description="Straight 3-lane road in dense IDM/MOBIL traffic (desired speeds 6-12 m/s), 80 s "
                        "(paper: a finite flow spawned within 180 m ahead; congested: a pack re-spawned ahead).",
            variants=("paper", "congested"),
            env_id="tendency/DenseHighway-v0",
            settings={"paper": _PAPER_TRAFFIC, "congested": {}},
            simulators=("highway", "sumo"),
        ),
        ScenarioSpec(
            name="static-obstacles",
            description="Weave through stationary obstacles to the route end (blocked: stop before a full block).",
            variants=("default", "blocked"),
            env_id="tendency/StaticObstacles-v0",
            settings={"default": {**_STATIC, "obstacle_rows": _WEAVE_ROWS},
                      "blocked": {**_STATIC, "obstacle_rows": _BLOCKED_ROWS}},
        ),
        ScenarioSpec(
            name="cut-in",
            description="A car in the left lane cuts in sharply 10 m ahead of the ego at t = 5.6 s; light traffic.",
            variants=("default",),
            env_id="tendency/CutIn-v0",
            settings={"default": {"n_traffic": 8, "cut_in_time_s": 5.6}},
            simulators=("highway", "sumo"),
        ),
        ScenarioSpec(
            name="curved-highway",
            description="dense-highway's paper traffic on a road that bends left and right in turn (arcs of "
                        "250 m radius, r500 / r1000: 500 / 1000 m, joined by clothoids; straight: none).",
            variants=(*CURVE_RADII_M, "straight"),
            env_id="tendency/CurvedHighway-v0",
            settings={**{name: {**_PAPER_TRAFFIC, "road_curvature": s_bends(radius)}
                         for name, radius in CURVE_RADII_M.items()},
                      "straight": dict(_PAPER_TRAFFIC)},
            simulators=("highway", "sumo"),
        ),
        ScenarioSpec(
            name="on-ramp",
            description="A 3-lane road with an acceleration lane on its right (joins at -60 m, ends at 220 m), "
                        "the paper's traffic density. merge: the ego starts on the acceleration lane and must "
                        "merge before it ends; main-road: the ego drives the main road, traffic merges in.",
            variants=("merge", "main-road"),
            env_id="tendency/OnRamp-v0",
            settings={"merge": {**_ON_RAMP, "ego_start_lane": 0},
                      "main-road": {**_ON_RAMP, "ego_start_lane": 1}},
            simulators=("highway", "sumo"),
        ),
        ScenarioSpec(
            name="lane-drop",
            description="A 3-lane road whose right lane ends at 300 m, the paper's traffic: the ego starts in "
                        "that lane and must leave it; traffic in it zips into the next.",
            variants=("default",),
            env_id="tendency/LaneDrop-v0",
            settings={"default": {**_PAPER_TRAFFIC, "ego_start_lane": 0, "lane_ends": ((0, DROP_END_M),)}},
            simulators=("highway", "sumo"),
        ),
        ScenarioSpec(
            name="commonroad",
            description="Recorded traffic of a CommonRoad scenario (--scenario-file): the ego replaces one recorded "
                        "vehicle, the others follow their recording.",
            variants=("default",),
            env_id="tendency/CommonRoadReplay-v0",
            simulators=("replay",),
        ),
        *(ScenarioSpec(
            name=f"highway-env:{env_id}",
            description=f"highway-env's own {env_id}, unmodified ({what}); the ego drives it through continuous "
                        f"actions at 10 Hz.",
            variants=("default",),
            env_id=f"tendency/HighwayEnv{label}-v0",
            settings={"default": {"simulator": "highway-env"}},
            simulators=("highway-env",),
        ) for env_id, label, what in (
            ("highway-v0", "Highway", "its traffic, duration, reward, termination and seeding"),
            ("highway-fast-v0", "HighwayFast", "its traffic, duration, reward, termination and seeding"),
            ("merge-v0", "Merge", "its 2-lane road with an on-ramp that joins as a lane ending 80 m on, its traffic, "
                                  "reward, termination past the ramp and seeding"))),
        ScenarioSpec(
            name="commonroad-interactive",
            description="A scenario of CommonRoad's interactive benchmark (--scenario-dir): SUMO drives the other "
                        "vehicles and they react to the ego; success = the goal region reached in time.",
            variants=("default",),
            env_id="tendency/CommonRoadInteractive-v0",
            simulators=("interactive",),
        ),
    )
}


# the scenarios of roads that curve, merge or drop a lane (docs/roads.md)
ROAD_SCENARIOS = ("curved-highway", "on-ramp", "lane-drop")


def scenario_spec(name: str) -> ScenarioSpec:
    """The spec of a named scenario; unknown names raise ``ConfigError``."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"unknown scenario {name!r}; allowed: {', '.join(sorted(SCENARIOS))}") from None


def make_scenario(name: str, variant: str = "default", *, duration_s: float | None = None,
                  config: ScenarioConfig | None = None, render_mode: str | None = None,
                  **overrides: Any) -> DrivingEnv:
    """Build the environment of a named scenario.

    Parameters
    ----------
    name, variant : the scenario (see ``SCENARIOS``) and one of its variants
    duration_s : time limit [s]; default the scenario's (80 s)
    config : a complete config to use instead of the variant's defaults (its ``name`` and ``variant``
        are replaced by the arguments)
    render_mode : ``None`` or ``"rgb_array"``
    overrides : any other ``ScenarioConfig`` field, e.g. ``n_traffic=10``
    """
    spec = scenario_spec(name)
    if duration_s is not None:
        overrides["duration_s"] = duration_s
    variant = spec.resolve_variant(variant)
    if config is None:
        resolved = spec.config(variant, **overrides)
    else:
        resolved = with_recorded_road(dataclasses.replace(config, name=name, variant=variant,
                                                          **coerce_fields(overrides)))
    if resolved.simulator == "highway-env":
        from tendency.scenarios.stock_highway_env import StockHighwayEnv

        return StockHighwayEnv(resolved, render_mode=render_mode)
    return DrivingEnv(resolved, render_mode=render_mode)

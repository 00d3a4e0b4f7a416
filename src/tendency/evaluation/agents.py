"""The agent ``tendency evaluate`` drives with, from its flags, and the settings it drives with.

- ``mpc``: the planner with its own lane objective.
- ``tendency``: the planner steered by a driving tendency: ``--tendency`` (a constant or ``greedy``), else a
  trained network: ``--checkpoint``, else the shipped model of the scenario and variant
  (:data:`tendency.models.SHIPPED`); with neither, the constant tendency 0.0 (and a note says so).
  ``--online`` keeps training the network while it drives (:mod:`tendency.learning.policy`).
- ``sac-e2e``: the end-to-end baseline's trained policy: ``--checkpoint``, else the shipped model; there is
  no untrained fallback.
- ``reactive-planner``: a peer, CommonRoad's reactive planner with its published settings
  (:mod:`tendency.agents.reactive_planner`, the ``tendency[peers]`` extra): on a replay its reference path is
  the lane the ego starts in, on an interactive scenario the goal's lane (as the MPC baseline's).

A trained policy is checked against the resolved scenario (agent, scenario, lane count, observation names)
before anything is written; the tendency network's planner settings come before the config file's
``planner:`` section (:func:`tendency.resolve.resolve_configs`).
"""
from __future__ import annotations

import pathlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Mapping

from tendency.errors import ConfigError
from tendency.names import END_TO_END, EVALUATED_AGENTS, MPC, REACTIVE_PLANNER, TENDENCY
from tendency.agents import GreedyTendency, MpcAgent, TendencyAgent
from tendency.learning.policy import learned_end_to_end, learned_tendency, resolve_checkpoint
from tendency.models import resolve_shipped
from tendency.resolve import resolve_configs
from tendency.agents.route import Route
from tendency.scenarios.interactive import GoalReference, goal_deadline, goal_lane

if TYPE_CHECKING:  # the planner stack is imported on use: the CLI imports this module to parse --agent
    from tendency.agents.base import Agent, TendencySource
    from tendency.planning.config import PlannerConfig

DEFAULT_TENDENCY = 0.0  # the tendency agent's constant without --tendency and without a trained network


@dataclass(frozen=True)
class AgentFlags:
    """The flags of ``tendency evaluate`` that choose the agent."""

    agent: str
    tendency: float | str | None = None  # --tendency: a constant in [-1, 1] or "greedy"
    checkpoint: pathlib.Path | None = None
    online: bool = False
    seed: int = 0  # the run seed (seeds the online learner's sampling)

    def check(self) -> None:
        """Refuse flag combinations that do not apply to the agent (one line each)."""
        if self.agent not in EVALUATED_AGENTS:
            raise ConfigError(f"--agent: unknown agent '{self.agent}'; allowed: {', '.join(EVALUATED_AGENTS)}")
        if self.tendency is not None:
            if self.agent != TENDENCY:
                raise ConfigError(f"--tendency: only applies to --agent {TENDENCY}")
            if self.tendency != "greedy" and not -1.0 <= self.tendency <= 1.0:
                raise ConfigError(f"--tendency: must be in [-1, 1] or 'greedy', got {self.tendency}")
            if self.checkpoint is not None:
                raise ConfigError("--checkpoint: give either --tendency or --checkpoint, not both")
        if self.checkpoint is not None and self.agent not in (TENDENCY, END_TO_END):
            raise ConfigError(f"--checkpoint: only applies to --agent {TENDENCY} or {END_TO_END}")
        if self.online:
            if self.agent != TENDENCY:
                raise ConfigError(f"--online: only applies to --agent {TENDENCY}")
            if self.tendency is not None:
                raise ConfigError("--online: keeps training a network; not with --tendency")

    @property
    def uses_policy(self) -> bool:
        """Drives with a trained policy (given or shipped), if there is one."""
        return self.agent in (TENDENCY, END_TO_END) and self.tendency is None


@dataclass
class EvaluationAgent:
    """The agent, the settings it drives with, and what the run directory records about it."""

    agent: Agent
    scenario_config: Any  # ScenarioConfig
    planner_config: PlannerConfig
    tendency: float | str | None  # the "tendency" of config.yaml and metrics.json
    learned: Any = None  # LearnedSource | LearnedEndToEnd: the trained policy and where it came from
    notes: list[str] = field(default_factory=list)  # one line each, for stderr
    trained_on: str | None = None  # "SCENARIO/VARIANT" of a policy trained on other traffic than it drives

    def config_entries(self) -> dict[str, Any]:
        """Entries of the run's config.yaml besides the resolved settings."""
        return {"tendency": self.tendency, **self.metrics_entries()}

    def metrics_entries(self) -> dict[str, Any]:
        """Entries of metrics.json once the episodes are done (the online learner's counters are final then)."""
        if self.learned is None:
            return {}
        return {"checkpoint": self.learned.record(),
                **({"model_trained_on": self.trained_on} if self.trained_on is not None else {})}


def make_agent(name: str, planner_config: PlannerConfig, n_lanes: int,
               tendency: TendencySource | str | None = None, *, mpc_lane: str | int = "middle",
               mpc_terminal_s=None, route: Route | None = None) -> Agent:
    """A planner agent: ``mpc`` (on the road's middle lane, or ``mpc_lane="start"``: the lane it starts in), or
    ``tendency`` with a constant, ``"greedy"`` or a callable tendency source, on ``route`` if given."""
    if name == MPC:
        return MpcAgent(planner_config, n_lanes=n_lanes, lane=mpc_lane, terminal_s=mpc_terminal_s)
    if name == TENDENCY:
        source = GreedyTendency() if tendency == "greedy" else (DEFAULT_TENDENCY if tendency is None else tendency)
        return TendencyAgent(source, planner_config, n_lanes=n_lanes, route=route)
    raise ConfigError(f"unknown planner agent '{name}'; allowed: {MPC}, {TENDENCY}")


def evaluation_agent(flags: AgentFlags, *, scenario: str, variant: str = "default", duration_s: float | None = None,
                     scenario_settings: Mapping[str, Any] | None = None,
                     sections: Mapping[str, Any] | None = None) -> EvaluationAgent:
    """Check the flags, resolve the run's settings and build its agent (module doc); writes nothing."""
    flags.check()
    if flags.agent == REACTIVE_PLANNER:  # a missing optional package is refused before the scenario is read
        from tendency.agents.reactive_planner import load_library

        load_library()
    loader = _PolicyLoader(flags)
    configs = resolve_configs(scenario, variant, duration_s=duration_s, scenario_settings=scenario_settings,
                              sections=sections,
                              trained_planner=loader.trained_planner if flags.uses_policy else None)
    scenario_config, planner_config = configs.scenario_config, configs.planner_config
    learned = loader.learned
    if flags.agent == END_TO_END:
        return EvaluationAgent(learned.agent, scenario_config, planner_config, tendency=None, learned=learned,
                               notes=loader.notes, trained_on=loader.trained_on)
    if flags.agent == REACTIVE_PLANNER:
        return EvaluationAgent(reactive_planner_agent(scenario_config, planner_config), scenario_config,
                               planner_config, tendency=None, notes=loader.notes)
    route = goal_route(scenario_config)
    if learned is not None:
        agent = make_agent(TENDENCY, planner_config, scenario_config.n_lanes, learned.source, route=route)
        label = "learned (online)" if flags.online else "learned"
        return EvaluationAgent(agent, scenario_config, planner_config, tendency=label, learned=learned,
                               notes=loader.notes, trained_on=loader.trained_on)
    # on a replay the baseline keeps the lane of the driver it replaces (docs/scenarios.md, "Replay")
    mpc_lane, terminal_s = ("start" if scenario_config.simulator == "replay" else "middle"), None
    if scenario_config.simulator == "interactive":  # toward the goal region (docs/scenarios.md)
        mpc_lane, terminal_s = goal_lane(scenario_config.scenario_dir), route.terminal_s
    agent = make_agent(flags.agent, planner_config, scenario_config.n_lanes, flags.tendency, mpc_lane=mpc_lane,
                       mpc_terminal_s=terminal_s, route=route)
    label = flags.tendency if flags.tendency is not None else (DEFAULT_TENDENCY if flags.agent == TENDENCY else None)
    return EvaluationAgent(agent, scenario_config, planner_config, tendency=label, notes=loader.notes)


def goal_route(scenario_config) -> Route | None:
    """On an interactive benchmark scenario, the route to its goal that a tendency-steered agent drives on: the goal's
    lane by its deadline (any lane for a goal without a position), on :class:`GoalReference`'s schedule; elsewhere
    None."""
    if scenario_config.simulator != "interactive":
        return None
    lane, deadline = goal_deadline(scenario_config.scenario_dir) or (None, 0.0)
    return Route(goal_lane=lane, deadline_s=deadline, terminal_s=GoalReference(scenario_config.scenario_dir))


def reactive_planner_agent(scenario_config, planner_config: PlannerConfig) -> Agent:
    """The reactive planner (module doc); one line naming ``tendency[peers]`` where it is not installed."""
    from tendency.agents.reactive_planner import ReactivePlannerAgent  # the optional package is imported on use

    lane = "start"
    if scenario_config.simulator == "interactive":
        lane = goal_lane(scenario_config.scenario_dir)
    return ReactivePlannerAgent(planner_config, lane=lane)


class _PolicyLoader:
    """Loads the trained policy once the scenario is resolved (the ``trained_planner`` step of
    :func:`~tendency.resolve.resolve_configs`), and returns the planner settings it was trained through."""

    def __init__(self, flags: AgentFlags) -> None:
        self.flags = flags
        self.learned = None
        self.notes: list[str] = []
        self.trained_on: str | None = None

    def trained_planner(self, scenario_config) -> dict[str, Any]:
        flags = self.flags
        resolved = self._resolve(scenario_config)
        if resolved is None:
            return {}
        self._note_other_traffic(resolved, scenario_config)
        if flags.agent == END_TO_END:
            self.learned = learned_end_to_end(resolved, scenario_config)
            return {}  # no planner drives
        self.learned = learned_tendency(resolved, scenario_config, online=flags.online, seed=flags.seed)
        return self.learned.planner_config

    def _note_other_traffic(self, resolved, scenario_config) -> None:
        """A policy trained on another scenario or variant than it drives (e.g. the congested model in the
        paper's traffic, or a highway model on a replay) is allowed; a note says so and the run records it."""
        meta = resolved.meta
        trained = f"{meta.get('scenario')}/{meta.get('variant')}"
        driving = f"{scenario_config.name}/{scenario_config.variant}"
        if trained != driving:
            self.trained_on = trained
            self.notes.append(f"model '{resolved.path}' was trained on {trained}; driving {driving}")

    def _resolve(self, scenario_config):
        """``--checkpoint``, else the shipped model; None (with a note) where the tendency agent has neither."""
        flags = self.flags
        if flags.checkpoint is not None:
            return resolve_checkpoint(flags.checkpoint)
        name, variant = scenario_config.name, scenario_config.variant
        resolved = resolve_shipped(flags.agent, name, variant)
        if resolved is not None:
            return resolved
        missing = f"no shipped model for {name}, variant {variant}"
        if flags.agent == END_TO_END:
            raise ConfigError(f"--agent {END_TO_END}: {missing}; pass --checkpoint")
        if flags.online:
            raise ConfigError(f"--online: {missing}; pass --checkpoint (the network to keep training)")
        self.notes.append(f"--agent {TENDENCY}: {missing}; driving with the constant tendency {DEFAULT_TENDENCY} "
                          f"(pass --tendency or --checkpoint)")
        return None

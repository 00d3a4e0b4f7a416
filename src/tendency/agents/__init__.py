"""Agents: the MPC baseline and the tendency-steered NMPC."""
from __future__ import annotations

from tendency.agents.base import Agent, Decision, TendencySource
from tendency.agents.planner_agents import GreedyTendency, MpcAgent, TendencyAgent
from tendency.agents.route import Route
from tendency.names import PLANNER_AGENTS
from tendency.planning.weights import lane_tendency

AGENTS = PLANNER_AGENTS

__all__ = ["AGENTS", "Agent", "Decision", "GreedyTendency", "MpcAgent", "Route", "TendencyAgent", "TendencySource",
           "lane_tendency"]

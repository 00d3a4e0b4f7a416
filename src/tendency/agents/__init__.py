"""Agents: the MPC baseline and the tendency-steered NMPC."""
from __future__ import annotations

from tendency.agents.base import Agent, Decision, TendencySource
from tendency.agents.planner_agents import GreedyTendency, MpcAgent, TendencyAgent
from tendency.names import PLANNER_AGENTS
from tendency.planning.weights import lane_tendency

AGENTS = PLANNER_AGENTS

__all__ = ["AGENTS", "Agent", "Decision", "GreedyTendency", "MpcAgent", "TendencyAgent", "TendencySource",
           "lane_tendency"]

"""tendency: safe, self-evolving decision-making and control of autonomous vehicles.

A Soft Actor-Critic learns a scalar *driving tendency* that steers a constrained nonlinear MPC,
hot-started by an IDM traffic-interaction model.
"""
from __future__ import annotations

__version__ = "0.1.0"

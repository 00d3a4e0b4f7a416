"""Typed errors raised at the edges (CLI, file load) and turned into one-line messages, exit 2."""
from __future__ import annotations


class TendencyError(Exception):
    """Base class of every error the CLI reports as a one-line message."""


class ConfigError(TendencyError, ValueError):
    """A user-supplied value (CLI flag, YAML key, checkpoint) is missing, unknown or out of range."""

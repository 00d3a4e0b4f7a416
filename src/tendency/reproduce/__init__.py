"""``tendency reproduce``: the paper's Section VI from one command (docs/reproduce.md).

| module | what |
| --- | --- |
| ``plan`` | presets, the compared agents, the resolved plan of jobs (``reproduce.yaml``) |
| ``workdir`` | the directory: refusal of a foreign one, ``reproduce.yaml``, which jobs are finished |
| ``jobs`` | one job with the functions behind ``tendency train`` / ``tendency evaluate`` |
| ``runner`` | the unfinished jobs under one progress bar (serially or as Ray tasks), then the outputs |
| ``results`` | ``comparison.json`` / ``comparison.md``: metrics, paired differences, training cost, the paper's table |
| ``figures`` | the figures (PNG + SVG) from the saved logs |
| ``video`` | a GIF per agent of the shared episode, from the simulator's renderer |
| ``report`` | ``report.html``, self-contained |
"""
from __future__ import annotations

from tendency.reproduce.plan import PRESETS, Preset, Request, build_plan
from tendency.reproduce.runner import redraw, reproduce

__all__ = ["PRESETS", "Preset", "Request", "build_plan", "redraw", "reproduce"]

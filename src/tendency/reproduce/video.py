"""One short GIF per agent of the shared episode, ``DIR/videos/AGENT.gif``.

The frames are drawn by the simulator's own off-screen renderer (:func:`tendency.scenarios.render.render_top_down`,
what ``DrivingEnv(render_mode="rgb_array").render()`` returns) from the episode log rather than by driving
the episode again: the log holds every vehicle's state at every step, so the clip shows exactly the
episode the figures and the table describe, and costs no planner solve. Vehicles that never move in the
episode are drawn as obstacles. A caption line above the road gives the agent, time and speed.
"""
from __future__ import annotations

import pathlib

import numpy as np
import yaml
from PIL import Image, ImageDraw

from tendency.perception.scene import LaneMap, Scene
from tendency.reporting.figures import load_episode
from tendency.reproduce.plan import AGENTS, Plan
from tendency.reproduce.workdir import job_dir
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.render import render_top_down

VIDEOS = "videos"
WIDTH_PX = 600
CAPTION_PX = 16
PALETTE = 32  # colours per frame (the renderer draws a handful; resizing blends a few more)


def write_all(root: pathlib.Path, plan: Plan) -> dict[str, pathlib.Path]:
    """A GIF of the shared episode for every agent of the main comparison; agent -> path."""
    out = root / VIDEOS
    out.mkdir(exist_ok=True)
    clips = {}
    for agent, job in plan.group("main").items():
        d = job_dir(root, job)
        config = ScenarioConfig.from_dict(yaml.safe_load((d / "config.yaml").read_text())["scenario_config"])
        ep = load_episode(d / "episodes" / f"episode_{plan.shared_episode:03d}.npz")
        clips[agent] = write_gif(ep, config, out / f"{agent}.gif", label=AGENTS[agent].label,
                                 seconds=plan.preset.video_s, fps=plan.preset.video_fps)
    return clips


def frames(ep: dict, config: ScenarioConfig, *, seconds: float, fps: int, label: str) -> list[Image.Image]:
    """Frames every ``1 / fps`` s over the first ``seconds`` of the episode log ``ep``."""
    lanes = LaneMap(n_lanes=config.n_lanes, lane_width=config.lane_width, right_edge=-config.lane_width / 2.0,
                    route_length=config.route_length)
    traffic, ids = ep["traffic"], ep["traffic_ids"]
    every = max(int(round(1.0 / (fps * config.dt))), 1)
    steps = np.arange(0, min(len(ep["time"]), int(round(seconds / config.dt)) + 1), every)
    never_moved = _never_moved(traffic, ids)
    out = []
    for k in steps:
        present = ids[k] >= 0
        scene = Scene(time=float(ep["time"][k]), ego=ep["ego"][k], traffic=traffic[k][present], lane_map=lanes,
                      traffic_ids=ids[k][present])
        road = render_top_down(scene, config, np.isin(ids[k][present], never_moved))
        img = Image.fromarray(road)
        img = img.resize((WIDTH_PX, max(int(round(img.height * WIDTH_PX / img.width)), 1)), Image.LANCZOS)
        frame = Image.new("RGB", (WIDTH_PX, img.height + CAPTION_PX), (255, 255, 255))
        frame.paste(img, (0, CAPTION_PX))
        ImageDraw.Draw(frame).text((4, 2), f"{label}   t = {scene.time:4.1f} s   v = {scene.ego[3]:4.1f} m/s",
                                   fill=(0, 0, 0))
        out.append(frame.quantize(colors=PALETTE, method=Image.Quantize.MEDIANCUT))
    return out


def write_gif(ep: dict, config: ScenarioConfig, path: pathlib.Path, *, label: str, seconds: float,
              fps: int) -> pathlib.Path:
    images = frames(ep, config, seconds=seconds, fps=fps, label=label)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0,
                   optimize=True)
    return path


def _never_moved(traffic: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Ids of the vehicles whose speed is zero at every step they are present (stationary obstacles)."""
    speeds = np.abs(np.nan_to_num(traffic[..., 3], nan=0.0))
    vids = np.unique(ids[ids >= 0])
    return np.array([v for v in vids if np.all(speeds[ids == v] == 0.0)], dtype=ids.dtype)

"""The paper's figures, redrawn from a run directory's episode logs (``episodes/episode_XXX.npz``).

- ``trajectory``: the s-d plane, ego box every ``box_every`` steps coloured by time, traffic and obstacle
  boxes, and the tendency (the lane coordinate it points at) over the ego's path.
- ``controls``: speed, front-wheel angle and tendency against time.
- ``distance``: bumper-to-bumper distance to the nearest vehicle against time.
- ``spatio_temporal``: s against t for the ego and every traffic vehicle, one panel per lane.
- ``road`` (a road that curves, or whose lanes begin or end): the world as it is, its lanes drawn where they are,
  the ego's path and boxes, the traffic at a few instants (:func:`road`).
"""
from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from tendency.collision import box_corners  # noqa: E402
from tendency.errors import ConfigError  # noqa: E402

LANE_WIDTH = 3.5  # [m] drawing default; the run's config.yaml holds the actual value


def load_episode(path: pathlib.Path) -> dict:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ConfigError(f"episode log '{path}' is unreadable: {exc}") from None


def _lanes(ax, n_lanes: int, s_lo: float, s_hi: float, lane_width: float) -> None:
    right = -lane_width / 2
    for j in range(n_lanes + 1):
        style = "-" if j in (0, n_lanes) else "--"
        ax.plot([s_lo, s_hi], [right + j * lane_width] * 2, style, color="0.5", lw=0.8)


def trajectory(ep: dict, ax=None, *, box_every: int = 10, window: tuple[float, float] | None = None,
               n_lanes: int = 3, lane_width: float = LANE_WIDTH, length: float = 5.0, width: float = 2.0,
               traffic_every: int | None = None, plan_every: int | None = None):
    """Ego boxes in the s-d plane coloured by time, traffic boxes every ``traffic_every`` steps (default: at
    the ego boxes' instants), the planned path every ``plan_every`` steps (default: none), the tendency's lane."""
    ego, time = ep["ego"], ep["time"]
    ax = ax or plt.subplots(figsize=(12, 3))[1]
    lo, hi = window or (float(ego[:, 0].min()) - 10, float(ego[:, 0].max()) + 30)
    _lanes(ax, n_lanes, lo, hi, lane_width)
    cmap = plt.get_cmap("viridis")
    colour_at = lambda k: cmap(k / max(len(time) - 1, 1))  # noqa: E731
    for k in np.arange(0, len(time), box_every):
        ax.add_patch(Polygon(box_corners(ego[k, :2], ego[k, 2], length, width), closed=True, fc=colour_at(k),
                             ec="k", lw=0.3, alpha=0.8))
    for k in np.arange(0, len(time), plan_every or len(time) + 1):
        plan = ep["plan"][k]
        ax.plot(plan[:, 0], plan[:, 1], "--", color="tab:red", lw=0.7, alpha=0.8,
                label="planned path" if k == 0 else None)
    for k in np.arange(0, len(time), traffic_every or box_every):
        colour = colour_at(k)
        traffic = ep["traffic"][k]
        ok = np.isfinite(traffic[:, 0]) & (traffic[:, 0] > lo - 10) & (traffic[:, 0] < hi + 10)
        for t in traffic[ok]:
            ax.add_patch(Polygon(box_corners(t[:2], t[2], length, width), closed=True, fc="none",
                                 ec=colour, lw=0.4, alpha=0.5))
    tendency = ep["tendency"]
    if np.isfinite(tendency).any():
        lane_coord = (np.clip(tendency, -1, 1) + 1) / 2 * (n_lanes - 1)
        ax.plot(ego[:, 0], -lane_width / 2 + (lane_coord + 0.5) * lane_width, color="tab:blue", lw=1.2,
                label="tendency (lane it points at)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=7)
    ax.plot(ego[:, 0], ego[:, 1], color="tab:orange", lw=1.0)
    ax.set_xlim(lo, hi)
    ax.set_ylim(-lane_width / 2 - 0.5, -lane_width / 2 + n_lanes * lane_width + 0.5)
    ax.set_xlabel("Frenet s [m]")
    ax.set_ylabel("Frenet d [m]")
    ax.set_aspect("auto")
    return ax


def controls(ep: dict, axes=None):
    t, ego, ctrl = ep["time"], ep["ego"], ep["control"]
    axes = axes if axes is not None else plt.subplots(3, 1, figsize=(8, 6), sharex=True)[1]
    axes[0].plot(t, ego[:, 3])
    axes[0].set_ylabel("speed [m/s]")
    axes[1].plot(t, np.degrees(ctrl[:, 1]))
    axes[1].set_ylabel("front wheel [deg]")
    axes[2].plot(t, ep["tendency"])
    axes[2].set_ylabel("tendency")
    axes[2].set_ylim(-1.05, 1.05)
    axes[2].set_xlabel("time [s]")
    return axes


def distance(ep: dict, ax=None):
    ax = ax or plt.subplots(figsize=(8, 2.5))[1]
    gap = np.where(np.isfinite(ep["min_gap_m"]), ep["min_gap_m"], np.nan)
    ax.plot(ep["time"], gap)
    ax.axhline(0.0, color="r", lw=0.8)
    ax.set_ylabel("min bumper gap [m]")
    ax.set_xlabel("time [s]")
    return ax


def spatio_temporal(ep: dict, axes=None, *, n_lanes: int = 3, lane_width: float = LANE_WIDTH):
    """s against t per lane: traffic in grey, the ego in colour while it is in that lane."""
    t, ego, traffic, ids = ep["time"], ep["ego"], ep["traffic"], ep["traffic_ids"]
    axes = axes if axes is not None else plt.subplots(n_lanes, 1, figsize=(8, 2.2 * n_lanes), sharex=True)[1]
    lane_of = lambda d: np.clip(np.floor((d + lane_width / 2) / lane_width), 0, n_lanes - 1)  # noqa: E731
    for row, j in enumerate(reversed(range(n_lanes))):  # leftmost lane on top
        ax = axes[row]
        for vid in np.unique(ids[ids >= 0]):
            mask = ids == vid
            k, col = np.nonzero(mask)
            s = traffic[k, col, 0]
            in_lane = lane_of(traffic[k, col, 1]) == j
            s = np.where(in_lane, s, np.nan)
            # a recycled vehicle jumps ahead: break its line there instead of drawing the jump
            s[1:][np.abs(np.diff(traffic[k, col, 0])) > 20.0] = np.nan
            ax.plot(t[k], s, color="0.6", lw=0.6)
        ax.plot(t, np.where(lane_of(ego[:, 1]) == j, ego[:, 0], np.nan), color="tab:red", lw=1.6)
        ax.set_ylabel(f"lane {j}\ns [m]")
    axes[-1].set_xlabel("time [s]")
    return axes


FIGURES = ("trajectory", "distance", "controls", "spatio_temporal")  # each episode's figures, in drawing order


def road_lane_map(run_dir: pathlib.Path):
    """The lane map of the run's road where it is not a straight road of whole lanes (its ``config.yaml``'s
    scenario), else None."""
    import yaml

    from tendency.scenarios.config import ScenarioConfig
    from tendency.scenarios.simulator import uniform_lane_map

    path = run_dir / "config.yaml"
    if not path.is_file():
        return None
    try:
        settings = (yaml.safe_load(path.read_text()) or {}).get("scenario_config") or {}
        if not (settings.get("road_curvature") or settings.get("lane_starts") or settings.get("lane_ends")):
            return None
        return uniform_lane_map(ScenarioConfig.from_dict(settings))
    except (yaml.YAMLError, ConfigError, TypeError, ValueError):
        return None


def commonroad_road(run_dir: pathlib.Path):
    """The real road of a CommonRoad run (a replay's ``scenario_file``, an interactive folder's ``NAME.cr.xml``;
    :func:`~tendency.scenarios.commonroad.road_geometry`) from its ``config.yaml``, or None (another scenario, or
    the file is no longer there)."""
    import yaml

    from tendency.scenarios.commonroad import road_geometry

    path = run_dir / "config.yaml"
    if not path.is_file():
        return None
    try:
        settings = (yaml.safe_load(path.read_text()) or {}).get("scenario_config") or {}
        if settings.get("scenario_file"):
            source = pathlib.Path(settings["scenario_file"])
        elif settings.get("scenario_dir"):
            folder = pathlib.Path(settings["scenario_dir"])
            source = folder / f"{folder.name}.cr.xml"
        else:
            return None
        return road_geometry(source) if source.is_file() else None
    except (yaml.YAMLError, ConfigError, TypeError, ValueError, OSError):
        return None


def real_road(ep: dict, geometry, ax=None, *, box_every: int = 20, length: float = 5.0, width: float = 2.0,
              margin_m: float = 40.0):
    """The episode on the CommonRoad road it was driven on, in the scenario's own frame: every lanelet's bounds
    as recorded (curves, ramps and lanes that begin or end as they are), the ego's path with its boxes every
    ``box_every`` steps coloured by time, the traffic's boxes at the same instants, within ``margin_m`` of the
    ego's path."""
    ego, time = ep["ego"], ep["time"]
    ax = ax or plt.subplots(figsize=(10, 6))[1]
    path, _ = geometry.to_world(ego[:, 0], ego[:, 1])
    lo, hi = path.min(axis=0) - margin_m, path.max(axis=0) + margin_m
    for bound in geometry.bounds:  # whole (the axes clip it), where it comes into view
        if np.all(bound.max(axis=0) >= lo) and np.all(bound.min(axis=0) <= hi):
            ax.plot(bound[:, 0], bound[:, 1], "-", color="0.5", lw=0.6)
    cmap = plt.get_cmap("viridis")
    colour_at = lambda k: cmap(k / max(len(time) - 1, 1))  # noqa: E731

    def boxes(states, **style):
        xy, yaw = geometry.to_world(states[:, 0], states[:, 1], states[:, 2])
        for centre, heading in zip(xy, yaw):
            if np.all(centre >= lo) and np.all(centre <= hi):
                ax.add_patch(Polygon(box_corners(centre, heading, length, width), closed=True, **style))

    for k in np.arange(0, len(time), box_every):
        boxes(ego[k:k + 1], fc=colour_at(k), ec="k", lw=0.3, alpha=0.8)
        traffic = ep["traffic"][k] if "traffic" in ep and len(ep["traffic"]) else np.zeros((0, 4))
        boxes(traffic[np.isfinite(traffic[:, 0])], fc="none", ec=colour_at(k), lw=0.4, alpha=0.5)
    ax.plot(path[:, 0], path[:, 1], color="tab:orange", lw=1.0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return ax


def road(ep: dict, lane_map, ax=None, *, box_every: int = 20, length: float = 5.0, width: float = 2.0):
    """The episode in the world frame: the lane boundaries of ``lane_map`` (curved through its curvilinear frame,
    :mod:`tendency.curvilinear`; a lane drawn only where it is), the ego's path with its boxes every ``box_every``
    steps coloured by time, the traffic's boxes at the same instants."""
    from tendency.curvilinear import CurvilinearFrame

    ego, time = ep["ego"], ep["time"]
    ax = ax or plt.subplots(figsize=(10, 6))[1]
    lo, hi = float(ego[:, 0].min()) - 20.0, float(ego[:, 0].max()) + 40.0
    frame = CurvilinearFrame(lane_map, lo - 50.0, hi + 50.0, step=1.0) if lane_map.curved else None

    def world(s, d):
        s, d = np.atleast_1d(np.asarray(s, dtype=float)), np.broadcast_to(d, np.shape(np.atleast_1d(s))).astype(float)
        return frame.to_world(s, d) if frame is not None else np.column_stack([s, d])

    def box(state, l_, w_):
        centre = world(state[0], state[1])[0]
        heading = state[2] + (frame.theta_at(float(state[0])) if frame is not None else 0.0)
        return box_corners(centre, heading, l_, w_)

    s = np.linspace(lo, hi, 400)
    bounds = lane_map.boundaries
    for j, d in enumerate(bounds):
        # a boundary is drawn where a lane on either side of it is there
        there = np.zeros_like(s, dtype=bool)
        for lane in (j - 1, j):
            if 0 <= lane < lane_map.n_lanes:
                there |= np.asarray(lane_map.lane_exists(np.full(s.shape, lane), s))
        xy = world(s, d)
        xy[~there] = np.nan
        ax.plot(xy[:, 0], xy[:, 1], "-" if j in (0, len(bounds) - 1) else "--", color="0.5", lw=0.8)
    cmap = plt.get_cmap("viridis")
    colour_at = lambda k: cmap(k / max(len(time) - 1, 1))  # noqa: E731
    for k in np.arange(0, len(time), box_every):
        ax.add_patch(Polygon(box(ego[k], length, width), closed=True, fc=colour_at(k), ec="k", lw=0.3, alpha=0.8))
        traffic = ep["traffic"][k] if "traffic" in ep and len(ep["traffic"]) else np.zeros((0, 4))
        for row in traffic[np.isfinite(traffic[:, 0]) & (traffic[:, 0] > lo) & (traffic[:, 0] < hi)]:
            ax.add_patch(Polygon(box(row, length, width), closed=True, fc="none", ec=colour_at(k), lw=0.4,
                                 alpha=0.5))
    path = world(ego[:, 0], ego[:, 1])
    ax.plot(path[:, 0], path[:, 1], color="tab:orange", lw=1.0)
    ax.set_aspect("equal" if frame is not None else "auto")  # a straight road is long and narrow
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return ax


def chosen_logs(run_dir: pathlib.Path, episodes: list[int] | None = None) -> list[pathlib.Path]:
    """The episode logs of ``run_dir`` to draw (all, or those of the indices ``episodes``); one-line errors."""
    logs = sorted((run_dir / "episodes").glob("episode_*.npz"))
    if not logs:
        raise ConfigError(f"'{run_dir}' holds no episodes/episode_XXX.npz: not a run directory")
    chosen = logs if episodes is None else [p for p in logs if int(p.stem.split("_")[1]) in episodes]
    if not chosen:
        raise ConfigError(f"--episode: none of {episodes} in '{run_dir}' (it has 0..{len(logs) - 1})")
    return chosen


def figure_paths(run_dir: pathlib.Path, out_dir: pathlib.Path, episodes: list[int] | None = None) -> list[pathlib.Path]:
    """The files :func:`draw_run` would write (to check them before drawing)."""
    has_road = road_lane_map(run_dir) is not None or commonroad_road(run_dir) is not None
    names = FIGURES + (("road",) if has_road else ())
    return [out_dir / f"{path.stem}_{name}.png" for path in chosen_logs(run_dir, episodes) for name in names]


def draw_run(run_dir: pathlib.Path, out_dir: pathlib.Path, episodes: list[int] | None = None) -> list[pathlib.Path]:
    """Write the four figures for each chosen episode of ``run_dir`` into ``out_dir``; return the files."""
    chosen = chosen_logs(run_dir, episodes)
    out_dir.mkdir(parents=True, exist_ok=True)
    lane_map = road_lane_map(run_dir)
    geometry = commonroad_road(run_dir) if lane_map is None else None
    written = []
    for path in chosen:
        ep = load_episode(path)
        stem = path.stem
        if lane_map is not None or geometry is not None:
            fig, ax = plt.subplots(figsize=(10, 6))
            if lane_map is not None:
                road(ep, lane_map, ax)
            else:
                real_road(ep, geometry, ax)
            ax.set_title(f"{run_dir.name} {stem}: road")
            fig.tight_layout()
            written.append(out_dir / f"{stem}_road.png")
            fig.savefig(written[-1], dpi=120)
            plt.close(fig)
        for name, draw, size in (("trajectory", trajectory, (12, 3)), ("distance", distance, (8, 2.5))):
            fig, ax = plt.subplots(figsize=size)
            draw(ep, ax)
            ax.set_title(f"{run_dir.name} {stem}: {name}")
            fig.tight_layout()
            written.append(out_dir / f"{stem}_{name}.png")
            fig.savefig(written[-1], dpi=120)
            plt.close(fig)
        for name, draw, shape in (("controls", controls, (3, 1)), ("spatio_temporal", spatio_temporal, (3, 1))):
            fig, axes = plt.subplots(*shape, figsize=(8, 6.5), sharex=True)
            draw(ep, axes)
            axes[0].set_title(f"{run_dir.name} {stem}: {name.replace('_', '-')}")
            fig.tight_layout()
            written.append(out_dir / f"{stem}_{name}.png")
            fig.savefig(written[-1], dpi=120)
            plt.close(fig)
    return written

"""The reproduction's figures, PNG and SVG under ``DIR/figures/``, redrawn from the saved logs only: the
job directories' episode logs (:func:`tendency.reporting.figures.load_episode`) and the training summaries.

The per-episode drawings (s-d trajectory, s-t diagram) are :mod:`tendency.reporting.figures`' own; this
module lays them out across agents. :data:`CAPTIONS` says what each figure shows (the report prints it).
"""
from __future__ import annotations

import pathlib
import warnings
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402

from tendency.learning.harness.curves import curve_on_grid  # noqa: E402
from tendency.reporting import figures as episode_figures  # noqa: E402
from tendency.reproduce.plan import AGENTS, DENSITY_AGENTS, THREE_AGENTS, Job, Plan  # noqa: E402
from tendency.reproduce.results import LEARNERS, training_summaries  # noqa: E402
from tendency.reproduce.workdir import job_dir  # noqa: E402

FIGURES = "figures"
SD_WINDOW_S = 20.0  # [s] of the shared episode in the s-d figure (boxes every 0.1 s)
SD_LEAD_S = 5.0  # [s] the window starts this long before the learned agent's first lane change
DPI = 110
COLOURS = {"learned": "tab:green", "mpc": "tab:blue", "sac-e2e": "tab:red", "greedy": "tab:orange",
           "tendency-0": "tab:purple"}
CAPTIONS: dict[str, str] = {
    "learning_curves": "Learning curves: moving-average episode return (last 10 episodes) against training steps, "
                       "mean ± std over seeds (thin lines: seeds).",
    "training_collisions": "Cumulative collisions during training against steps (episode by episode where the "
                           "training run's episodes.csv is there; otherwise per 10 000-step block of the summary).",
    "st_diagram": "Spatio-temporal (s–t) diagram of the shared episode per agent and lane (left lane on top): "
                  "every traffic vehicle in grey, the ego in red while it is in that lane.",
    "sd_trajectory": "The shared episode in the s–d plane: the ego box every 0.1 s coloured by time over the "
                     f"{SD_WINDOW_S:g} s window, traffic boxes every 1 s (same colours), the planned path every 2 s "
                     "(dashed) and the lane the tendency points at (blue).",
    "controls": "Speed and front-wheel (steering) angle against time in the shared episode: learned tendency, "
                "MPC and SAC end-to-end.",
    "min_distance": "Bumper-to-bumper distance to the nearest vehicle against time in the shared episode.",
    "static_obstacles": "Static obstacles: weaving through the rows (ego box every 0.1 s; obstacles in grey outline).",
    "blocked_stop": "Blocked road: every lane closed at s ≈ 120 m; the ego stops safely before the block "
                    "(speed and gap against time below).",
    "cut_in": "Cut-in: speed and gap to the nearest vehicle against time; the car ahead in the left lane cuts in "
              "at the dotted line.",
    "density": "Mean speed (± std over episodes) against the number of traffic vehicles (dense-highway, paper); "
               "a red cross marks a point with collisions (count beside it).",
}


def draw_all(root: pathlib.Path, plan: Plan, comparison: dict[str, Any]) -> list[pathlib.Path]:
    """Every figure of :data:`CAPTIONS` as ``DIR/figures/NAME.png`` and ``.svg``; returns the PNG paths."""
    out = root / FIGURES
    out.mkdir(exist_ok=True)
    k = plan.shared_episode
    main = {a: _episode(root, job, k) for a, job in plan.group("main").items()}
    drawn = [
        _save(learning_curves(root, plan), out, "learning_curves"),
        _save(training_collisions(root, plan), out, "training_collisions"),
        _save(st_diagram(main), out, "st_diagram"),
        _save(sd_trajectory(main), out, "sd_trajectory"),
        _save(controls({a: main[a] for a in THREE_AGENTS}), out, "controls"),
        _save(min_distance(main), out, "min_distance"),
        _save(static_obstacles({a: _episode(root, j, 0) for a, j in plan.group("static-obstacles").items()}),
              out, "static_obstacles"),
        _save(blocked_stop({a: _episode(root, j, 0) for a, j in plan.group("blocked").items()}), out, "blocked_stop"),
        _save(cut_in({a: _episode(root, j, 0) for a, j in plan.group("cut-in").items()}), out, "cut_in"),
        _save(density(comparison["density"]), out, "density"),
    ]
    return drawn


# --- loading ---------------------------------------------------------------------------------------
class Episode(dict):
    """An episode log (``load_episode``) with the scenario it was driven in (``.scenario``)."""

    scenario: dict[str, Any]

    @property
    def geometry(self) -> dict[str, Any]:
        c = self.scenario
        return {"n_lanes": c["n_lanes"], "lane_width": c["lane_width"], "length": c["vehicle"]["length"],
                "width": c["vehicle"]["width"]}


def _episode(root: pathlib.Path, job: Job, k: int) -> Episode:
    d = job_dir(root, job)
    ep = Episode(episode_figures.load_episode(d / "episodes" / f"episode_{k:03d}.npz"))
    ep.scenario = yaml.safe_load((d / "config.yaml").read_text())["scenario_config"]
    return ep


def window(ep: dict, t0: float, t1: float) -> dict:
    """The steps of ``ep`` with ``t0 <= time < t1`` (per-step arrays sliced, flags kept)."""
    keep = (ep["time"] >= t0 - 1e-9) & (ep["time"] < t1 - 1e-9)
    n = len(ep["time"])
    return {k: (v[keep] if getattr(v, "ndim", 0) >= 1 and len(v) == n else v) for k, v in ep.items()}


def _save(fig, out: pathlib.Path, name: str) -> pathlib.Path:
    fig.savefig(out / f"{name}.png", dpi=DPI)
    fig.savefig(out / f"{name}.svg")
    plt.close(fig)
    return out / f"{name}.png"


def _label(agent: str) -> str:
    return AGENTS[agent].label


# --- training --------------------------------------------------------------------------------------
def learning_curves(root: pathlib.Path, plan: Plan):
    fig, axes = plt.subplots(1, len(LEARNERS), figsize=(11, 3.6))
    for ax, learner in zip(axes, LEARNERS):
        source, summaries = training_summaries(root, plan, learner)
        total = max(int(s["steps"]) for s, _ in summaries)
        grid = np.linspace(0, total, 201)[1:]
        table = np.stack([curve_on_grid(np.array([p["step"] for p in s["return_curve"]], dtype=float),
                                        np.array([p["moving_average"] for p in s["return_curve"]], dtype=float),
                                        grid) for s, _ in summaries])
        for s_row, (s, _) in zip(table, summaries):
            ax.plot(grid, s_row, lw=0.6, alpha=0.5, label=f"seed {s['seed']}")
        with warnings.catch_warnings():  # an all-NaN column before the first episode ends
            warnings.simplefilter("ignore", RuntimeWarning)
            mean, std = np.nanmean(table, axis=0), np.nanstd(table, axis=0)
        ax.plot(grid, mean, color="k", lw=1.8, label=f"mean of {len(summaries)}")
        ax.fill_between(grid, mean - std, mean + std, color="k", alpha=0.15, lw=0, label="± std")
        ax.set_title(f"{learner}: {source}", fontsize=9)
        ax.set_xlabel("training step")
        ax.set_ylabel("episode return (moving average)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig


def cumulative_collisions(summary: dict, episodes: list[dict]) -> tuple[np.ndarray, np.ndarray, str]:
    """(steps, cumulative collisions, resolution) of one training seed: episode by episode from its
    episodes.csv rows or a return curve with ``collided``, else by 10 000-step block of the summary."""
    steps = int(summary["steps"])
    rows = episodes or [p for p in summary.get("return_curve", []) if "collided" in p]
    if rows:
        end = np.array([float(r.get("end_step", r.get("step"))) for r in rows])
        hit = np.array([str(r["collided"]).lower() in ("true", "1") for r in rows], dtype=float)
        return np.concatenate([[0.0], end, [steps]]), np.concatenate([[0.0], np.cumsum(hit), [hit.sum()]]), "episodes"
    blocks = summary.get("collisions_per_10k_steps") or [summary.get("collisions", 0)]
    ends = np.minimum(np.arange(1, len(blocks) + 1) * 10_000.0, steps)
    return np.concatenate([[0.0], ends]), np.concatenate([[0.0], np.cumsum(blocks)]), "10k-step blocks"


def training_collisions(root: pathlib.Path, plan: Plan):
    fig, axes = plt.subplots(1, len(LEARNERS), figsize=(11, 3.2))
    for ax, learner in zip(axes, LEARNERS):
        source, summaries = training_summaries(root, plan, learner)
        for s, episodes in summaries:
            x, y, how = cumulative_collisions(s, episodes)
            ax.step(x, y, where="post", label=f"seed {s['seed']} ({how}): {int(y[-1])}")
        ax.set_title(f"{learner}: {source}", fontsize=9)
        ax.set_xlabel("training step")
        ax.set_ylabel("collisions so far")
        ax.set_ylim(bottom=0, top=max(ax.get_ylim()[1], 1.0))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return fig


# --- the shared episode ----------------------------------------------------------------------------
def st_diagram(eps: dict[str, Episode]):
    n_lanes = next(iter(eps.values())).geometry["n_lanes"]
    fig, axes = plt.subplots(n_lanes, len(eps), figsize=(3.0 * len(eps), 1.9 * n_lanes + 0.6), sharex=True,
                             sharey=True, squeeze=False)
    for col, (agent, ep) in enumerate(eps.items()):
        g = ep.geometry
        episode_figures.spatio_temporal(ep, axes[:, col], n_lanes=g["n_lanes"], lane_width=g["lane_width"])
        axes[0, col].set_title(_label(agent), fontsize=9)
        if col:
            for ax in axes[:, col]:
                ax.set_ylabel("")
    fig.tight_layout()
    return fig


def sd_trajectory(eps: dict[str, Episode]):
    learned = eps.get("learned") or next(iter(eps.values()))
    changes = np.flatnonzero(np.diff(learned["lane"]) != 0)
    t0 = max(float(learned["time"][changes[0]]) - SD_LEAD_S, 0.0) if changes.size else 0.0
    parts = {a: window(ep, t0, t0 + SD_WINDOW_S) for a, ep in eps.items()}
    lo = min(float(p["ego"][0, 0]) for p in parts.values()) - 10.0
    hi = max(float(p["ego"][-1, 0]) for p in parts.values()) + 30.0
    fig, axes = plt.subplots(len(parts), 1, figsize=(12, 2.1 * len(parts) + 0.4), sharex=True, squeeze=False)
    for ax, (agent, part) in zip(axes[:, 0], parts.items()):
        episode_figures.trajectory(part, ax, box_every=1, traffic_every=10, plan_every=20, window=(lo, hi),
                                   **eps[agent].geometry)
        ax.set_title(f"{_label(agent)}: t = {part['time'][0]:.1f}–{part['time'][-1]:.1f} s", fontsize=9)
        ax.set_xlabel("")
    axes[-1, 0].set_xlabel("Frenet s [m]")
    fig.tight_layout()
    return fig


def _speed(ep: dict) -> np.ndarray:
    return ep["ego"][:, 3]


def _gap(ep: dict) -> np.ndarray:
    return np.where(np.isfinite(ep["min_gap_m"]), ep["min_gap_m"], np.nan)


def _steering_deg(ep: dict) -> np.ndarray:
    return np.degrees(ep["control"][:, 1])


def _series(eps: dict[str, Episode], ax, values, ylabel: str) -> None:
    """One line per agent of ``values(ep)`` against time."""
    for agent, ep in eps.items():
        ax.plot(ep["time"], values(ep), color=COLOURS[agent], lw=1.1, label=_label(agent))
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if values is _gap:
        ax.axhline(0.0, color="r", lw=0.8)
        ax.set_ylim(bottom=-0.5, top=min(max(ax.get_ylim()[1], 1.0), 30.0))


def _time_figure(eps: dict[str, Episode], panels, height: float):
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, height), sharex=True, squeeze=False)
    for ax, (values, ylabel) in zip(axes[:, 0], panels):
        _series(eps, ax, values, ylabel)
    axes[0, 0].legend(fontsize=7, ncol=len(eps), loc="lower right")
    axes[-1, 0].set_xlabel("time [s]")
    return fig, axes[:, 0]


def controls(eps: dict[str, Episode]):
    fig, _ = _time_figure(eps, [(_speed, "speed [m/s]"), (_steering_deg, "front-wheel angle [deg]")], 5.0)
    fig.tight_layout()
    return fig


def min_distance(eps: dict[str, Episode]):
    fig, _ = _time_figure(eps, [(_gap, "gap to nearest vehicle [m]")], 3.2)
    fig.tight_layout()
    return fig


# --- the other scenarios ---------------------------------------------------------------------------
def _sd_panels(eps: dict[str, Episode], axes) -> None:
    hi = max(float(ep["ego"][:, 0].max()) for ep in eps.values()) + 30.0
    for ax, (agent, ep) in zip(axes, eps.items()):
        episode_figures.trajectory(ep, ax, box_every=1, traffic_every=len(ep["time"]), plan_every=20,
                                   window=(-10.0, hi), **ep.geometry)
        s = ep["ego"][-1]
        ax.set_title(f"{_label(agent)}: {str(ep['end_reason'])} at s = {s[0]:.0f} m, t = {ep['time'][-1]:.1f} s",
                     fontsize=9)
        ax.set_xlabel("")


def static_obstacles(eps: dict[str, Episode]):
    fig, axes = plt.subplots(len(eps), 1, figsize=(12, 2.2 * len(eps) + 0.4), sharex=True, squeeze=False)
    _sd_panels(eps, axes[:, 0])
    axes[-1, 0].set_xlabel("Frenet s [m]")
    fig.tight_layout()
    return fig


def blocked_stop(eps: dict[str, Episode]):
    fig = plt.figure(figsize=(12, 2.2 * len(eps) + 4.4))
    grid = fig.add_gridspec(len(eps) + 2, 1)
    sd = [fig.add_subplot(grid[i, 0]) for i in range(len(eps))]
    _sd_panels(eps, sd)
    sd[-1].set_xlabel("Frenet s [m]")
    tax = fig.add_subplot(grid[len(eps), 0])
    _series(eps, tax, _speed, "speed [m/s]")
    gax = fig.add_subplot(grid[len(eps) + 1, 0], sharex=tax)
    _series(eps, gax, _gap, "gap to nearest [m]")
    gax.set_xlabel("time [s]")
    tax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def cut_in(eps: dict[str, Episode]):
    fig, axes = _time_figure(eps, [(_speed, "speed [m/s]"), (_gap, "gap to nearest [m]")], 5.0)
    t_cut = next(iter(eps.values())).scenario.get("cut_in_time_s")
    if t_cut is not None:
        for ax in axes:
            ax.axvline(t_cut, color="0.3", ls=":", lw=1.0)
    fig.tight_layout()
    return fig


def density(points: dict[str, dict[str, Any]]):
    fig, ax = plt.subplots(figsize=(8, 4))
    counts = np.array([int(n) for n in points], dtype=float)
    agents = [a for a in DENSITY_AGENTS if all(a in points[n] for n in points)]
    offsets = np.linspace(-0.3, 0.3, len(agents)) if len(agents) > 1 else [0.0]
    crashed = False
    for off, agent in zip(offsets, agents):
        rows = [points[n][agent] for n in points]
        mean = np.array([r["mean_speed_mps"] for r in rows])
        std = np.array([r["speed_std_mps"] for r in rows])
        ax.errorbar(counts + off, mean, yerr=std, fmt="o-", color=COLOURS[agent], capsize=3, lw=1.2, ms=4,
                    label=_label(agent))
        for x, y, r in zip(counts + off, mean, rows):
            if r["collisions"]:
                crashed = True
                ax.plot(x, y, "x", color="red", ms=11, mew=2.2)
                ax.annotate(str(r["collisions"]), (x, y), textcoords="offset points", xytext=(6, 6), color="red",
                            fontsize=8)
    if not crashed:
        ax.text(0.99, 0.97, "no collisions at any density", transform=ax.transAxes, ha="right", va="top",
                fontsize=8)
    ax.set_xticks(counts)
    ax.set_xlabel("traffic vehicles (scenario.n_traffic)")
    ax.set_ylabel("mean speed [m/s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig

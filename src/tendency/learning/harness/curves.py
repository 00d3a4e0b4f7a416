"""Learning curves: moving-average episode return, convergence step, and the multi-seed figure.

Definitions (also in ``docs/learning.md``):

- **moving average** ``MA_k``: mean return of episodes ``max(0, k - w + 1) .. k`` (trailing window of
  ``w`` episodes, shorter at the start), placed at the step episode ``k`` ended;
- **plateau**: the mean of ``MA_k`` over the episodes that ended in the last ``plateau_fraction`` (20 %) of
  the run's steps (the last episode if none did);
- **steps_to_converge**: the end step of the first episode ``k`` such that ``|MA_j - plateau| <=
  tolerance * |plateau|`` (5 %) for every ``j >= k``; ``None`` if the last point is outside the band.
"""
from __future__ import annotations

import csv
import pathlib

import numpy as np


def moving_average(returns: np.ndarray, window: int) -> np.ndarray:
    r = np.asarray(returns, dtype=float)
    c = np.concatenate([[0.0], np.cumsum(r)])
    k = np.arange(1, len(r) + 1)
    lo = np.maximum(k - window, 0)
    return (c[k] - c[lo]) / (k - lo)


def plateau_and_convergence(end_steps: np.ndarray, returns: np.ndarray, *, total_steps: int, window: int,
                            plateau_fraction: float, tolerance: float) -> tuple[float | None, int | None]:
    """(plateau return, steps_to_converge) of one run; (None, None) without episodes."""
    steps = np.asarray(end_steps, dtype=float)
    if steps.size == 0:
        return None, None
    ma = moving_average(returns, window)
    tail = steps >= (1.0 - plateau_fraction) * total_steps
    if not tail.any():
        tail[-1] = True
    plateau = float(np.mean(ma[tail]))
    inside = np.abs(ma - plateau) <= tolerance * abs(plateau)
    if not inside[-1]:
        return plateau, None
    outside = np.flatnonzero(~inside)
    first = int(outside[-1]) + 1 if outside.size else 0
    return plateau, int(steps[first])


def curve_on_grid(end_steps: np.ndarray, ma: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The moving average as a step function of training steps: at step ``t`` the MA of the last episode
    finished by ``t`` (NaN before the first one)."""
    idx = np.searchsorted(np.asarray(end_steps), grid, side="right") - 1
    out = np.full(grid.shape, np.nan)
    ok = idx >= 0
    out[ok] = np.asarray(ma)[idx[ok]]
    return out


def write_learning_curve(out: pathlib.Path, curves: dict[int, tuple[np.ndarray, np.ndarray]], *,
                         total_steps: int, every: int, title: str) -> pathlib.Path:
    """``learning_curve.csv`` (step, one column per seed, mean, std) and ``learning_curve.png`` (mean ± std
    over seeds of the moving-average return against steps, seeds as thin lines). Returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.arange(every, total_steps + 1, every)
    seeds = sorted(curves)
    table = np.stack([curve_on_grid(*curves[s], grid) for s in seeds], axis=1) if seeds else np.zeros((len(grid), 0))
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(table, axis=1)
            std = np.nanstd(table, axis=1)
    with (out / "learning_curve.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["step", *[f"seed_{s}" for s in seeds], "mean", "std"])
        for i, t in enumerate(grid):
            w.writerow([int(t), *[_fmt(v) for v in table[i]], _fmt(mean[i]), _fmt(std[i])])
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for k, s in enumerate(seeds):
        ax.plot(grid, table[:, k], lw=0.7, alpha=0.5, label=f"seed {s}")
    ax.plot(grid, mean, color="k", lw=2.0, label=f"mean of {len(seeds)} run{'s' if len(seeds) != 1 else ''}")
    ax.fill_between(grid, mean - std, mean + std, color="k", alpha=0.15, lw=0, label="± std")
    ax.set_xlabel("training step")
    ax.set_ylabel("episode return (moving average)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path = out / "learning_curve.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def _fmt(v: float) -> str:
    return "" if not np.isfinite(v) else f"{v:.4f}"

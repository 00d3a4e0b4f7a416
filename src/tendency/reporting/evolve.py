"""The figure of ``tendency evolve``: per-episode mean speed of the frozen and the evolving model, with running
means, and the paired difference per episode with its running mean."""
from __future__ import annotations

import pathlib
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402


def running_mean(values: np.ndarray) -> np.ndarray:
    """Mean of the first k values, for every k (the curve settles as episodes accumulate)."""
    values = np.asarray(values, dtype=float)
    return np.cumsum(values) / np.arange(1, values.size + 1) if values.size else values


def draw_evolve(report: dict[str, Any], stem: pathlib.Path) -> list[pathlib.Path]:
    """Draw ``report`` (evolve.json's content) to ``stem``.png and ``stem``.svg; returns the paths."""
    rows = report["episodes"]
    k = np.array([r["episode"] for r in rows]) + 1
    frozen = np.array([r["frozen_mps"] for r in rows])
    evolving = np.array([r["evolving_mps"] for r in rows])
    diff = evolving - frozen
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True,
                                      gridspec_kw={"height_ratios": [3, 2]})
    for values, label, colour in ((frozen, "frozen", "tab:blue"), (evolving, "evolving", "tab:orange")):
        top.plot(k, values, "o", ms=4, alpha=0.6, color=colour, label=f"{label}: episode mean")
        top.plot(k, running_mean(values), "-", lw=2, color=colour, label=f"{label}: running mean")
    top.set_ylabel("mean speed [m/s]")
    top.legend(fontsize=8, ncol=2)
    top.grid(alpha=0.3)
    bottom.axhline(0.0, color="0.4", lw=0.8)
    bottom.bar(k, diff, color=np.where(diff >= 0, "tab:green", "tab:red"), alpha=0.6, label="evolving − frozen")
    bottom.plot(k, running_mean(diff), "-", lw=2, color="k", label="running mean")
    last = report["last_episodes"]
    if last["se_mps"] is not None:
        lo = k[-last["episodes"]] - 0.5
        bottom.fill_between([lo, k[-1] + 0.5], last["mean_mps"] - 2 * last["se_mps"],
                            last["mean_mps"] + 2 * last["se_mps"], color="0.6", alpha=0.3,
                            label=f"last {last['episodes']}: mean ± 2 s.e.")
    bottom.xaxis.set_major_locator(MaxNLocator(integer=True))
    bottom.set_xlabel("episode")
    bottom.set_ylabel("paired difference [m/s]")
    bottom.legend(fontsize=8)
    bottom.grid(alpha=0.3)
    c = report["command"]
    fig.suptitle(f"self-evolution on {c['scenario']} ({c['variant']}), seed {c['seed']}", fontsize=10)
    fig.tight_layout()
    stem = pathlib.Path(stem)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    for path in paths:
        tmp = path.with_name(f".{path.name}.tmp{path.suffix}")
        fig.savefig(tmp, dpi=120, metadata={"Date": None} if path.suffix == ".svg" else None)
        tmp.replace(path)
    plt.close(fig)
    return paths

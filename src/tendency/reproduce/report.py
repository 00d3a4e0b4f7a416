"""``DIR/report.html``: one self-contained page (figures and clips embedded as base64, no network) with the
tables, the figures, the training cost, the exact command, the resolved plan and configuration, package
versions and the git revision. Each figure links its SVG beside the report."""
from __future__ import annotations

import base64
import html
import pathlib
import re
from typing import Any

import yaml

from tendency.reproduce.figures import CAPTIONS, FIGURES
from tendency.reproduce.plan import AGENTS, Plan
from tendency.reproduce.results import PAPER_LABEL, Table, tables
from tendency.reproduce.workdir import PLAN_FILE, job_dir

REPORT = "report.html"
_NUMERIC = re.compile(r"^[-+−]?[\d.]|^—$")  # right-aligned cells: numbers and the empty mark
SECTIONS = (("Learning", ("learning_curves", "training_collisions")),
            ("The shared episode", ("sd_trajectory", "st_diagram", "controls", "min_distance")),
            ("Other scenarios", ("static_obstacles", "blocked_stop", "cut_in")),
            ("Beyond the paper: traffic density", ("density",)))
CSS = """
body { font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #222; margin: 0; background: #fafafa; }
main { max-width: 1240px; margin: 0 auto; padding: 24px 28px 60px; background: #fff; }
h1 { font-size: 26px; margin: 0 0 4px; } h2 { font-size: 20px; margin: 36px 0 8px; border-bottom: 1px solid #ddd; }
h3 { font-size: 16px; margin: 22px 0 6px; } .meta { color: #666; font-size: 13px; }
.scroll { overflow-x: auto; } table { border-collapse: collapse; font-size: 13px; margin: 6px 0; }
th, td { border: 1px solid #ddd; padding: 4px 8px; text-align: right; white-space: nowrap; }
th { white-space: normal; vertical-align: bottom; min-width: 60px; }
th:first-child, td:first-child, .text { text-align: left; } th { background: #f2f2f2; }
.paper { background: #fbf5e6; color: #6b5520; } .note { color: #555; font-size: 13px; max-width: 900px; }
figure { margin: 14px 0 22px; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 13px; color: #444; } pre { background: #f6f6f6; padding: 10px; font-size: 12px; overflow-x: auto; }
code { background: #f2f2f2; padding: 1px 4px; } .clips { display: grid; grid-template-columns: 1fr; gap: 10px; }
.clips img { width: 600px; max-width: 100%; image-rendering: pixelated; }
"""


def write(root: pathlib.Path, plan: Plan, header: dict[str, Any], comparison: dict[str, Any],
          clips: dict[str, pathlib.Path]) -> pathlib.Path:
    page = root / REPORT
    page.write_text(render(root, plan, header, comparison, clips))
    return page


def render(root: pathlib.Path, plan: Plan, header: dict[str, Any], comparison: dict[str, Any],
           clips: dict[str, pathlib.Path]) -> str:
    r = comparison["reproduction"]
    v = header.get("versions") or {}
    all_tables = tables(comparison)
    parts = [
        "<h1>Safe self-evolving decision-making: reproduction of Section VI</h1>",
        f"<p class='meta'>preset <b>{_e(r['preset'])}</b> · {_e(r['scenario'])} ({_e(r['variant'])}) · "
        f"run seed {r['seed']} · {'models retrained here' if r['retrain'] else 'shipped models'} · "
        f"started {_e(header.get('started', ''))} · git {_e(v.get('git') or 'unknown')}</p>",
        "<p>Every agent drives the same traffic (episode seeds derive from the run seed). The learned tendency "
        "steers a constrained NMPC; MPC is the same planner with its own lane objective; SAC end-to-end drives "
        "the car directly with no safety layer. Numbers in the shaded columns are the paper's, measured in "
        "CARLA in its own traffic, for reference only.</p>",
        _table(all_tables[0]),
        *[_section(title, names, root) for title, names in SECTIONS],
        "<h2>All tables</h2>", *[_table(t) for t in all_tables[1:]],
        "<h2>Videos of the shared episode</h2>",
        f"<p class='note'>Episode {plan.shared_episode}, first {plan.preset.video_s:g} s at {plan.preset.video_fps} "
        "frames per second, drawn off-screen by the simulator's renderer from the episode logs (green: ego, "
        "blue: traffic, red: obstacles).</p>",
        "<div class='clips'>" + "".join(
            f"<div><b>{_e(AGENTS[a].label)}</b> (<a href='videos/{p.name}'>{p.name}</a>)<br>"
            f"<img alt='{_e(a)}' src='data:image/gif;base64,{_b64(p)}'></div>" for a, p in clips.items()) + "</div>",
        "<h2>How this was made</h2>",
        f"<p>Command:</p><pre>{_e(header.get('command', ''))}</pre>",
        "<p>Re-running the same command continues an interrupted reproduction (finished jobs are kept); "
        f"<code>tendency plot {_e(str(root))}</code> redraws every figure, the videos and this page from the "
        "saved logs.</p>",
        _versions(v),
        f"<details><summary>Resolved plan ({PLAN_FILE})</summary><pre>{_e((root / PLAN_FILE).read_text())}</pre>"
        "</details>",
        f"<details><summary>Resolved configuration of the main runs (scenario and planner, "
        f"jobs/{plan.group('main')['mpc'].name}/config.yaml)</summary><pre>{_e(_main_config(root, plan))}</pre>"
        "</details>",
    ]
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>tendency reproduction ({_e(r['preset'])})</title><style>{CSS}</style></head><body><main>"
            + "\n".join(parts) + "</main></body></html>\n")


def _section(title: str, names: tuple[str, ...], root: pathlib.Path) -> str:
    out = [f"<h2>{_e(title)}</h2>"]
    for name in names:
        png = root / FIGURES / f"{name}.png"
        out.append(f"<figure><img alt='{name}' src='data:image/png;base64,{_b64(png)}'>"
                   f"<figcaption>{_e(CAPTIONS[name])} <a href='{FIGURES}/{name}.svg'>SVG</a></figcaption></figure>")
    return "\n".join(out)


def _table(t: Table) -> str:
    """Paper columns shaded; a column of text (judged by its first row) left-aligned."""
    first = t.rows[0] if t.rows else t.header
    attrs = [" ".join(c for c, on in (("paper", h.startswith(PAPER_LABEL)), ("text", not _NUMERIC.match(v))) if on)
             for h, v in zip(t.header, first)]
    attrs = [f' class="{a}"' if a else "" for a in attrs]

    def cells(tag: str, texts) -> str:
        return "".join(f"<{tag}{a}>{_e(x)}</{tag}>" for x, a in zip(texts, attrs))

    body = "".join(f"<tr>{cells('td', row)}</tr>" for row in t.rows)
    note = f"<p class='note'>{_e(t.note)}</p>" if t.note else ""
    return f"<h3>{_e(t.title)}</h3><div class='scroll'><table><tr>{cells('th', t.header)}</tr>{body}</table></div>{note}"


def _versions(v: dict[str, Any]) -> str:
    rows = [("tendency", v.get("tendency")), ("python", v.get("python")), ("git revision", v.get("git")),
            *sorted((v.get("packages") or {}).items())]
    return ("<h3>Versions</h3><div class='scroll'><table>"
            + "".join(f"<tr><td>{_e(k)}</td><td>{_e(str(x))}</td></tr>" for k, x in rows) + "</table></div>")


def _main_config(root: pathlib.Path, plan: Plan) -> str:
    cfg = yaml.safe_load((job_dir(root, plan.group("main")["mpc"]) / "config.yaml").read_text())
    return yaml.safe_dump({k: cfg[k] for k in ("scenario_config", "planner_config") if k in cfg}, sort_keys=False)


def _b64(path: pathlib.Path) -> str:
    return base64.b64encode(path.read_bytes()).decode("ascii")


def _e(text: str) -> str:
    return html.escape(str(text), quote=True)

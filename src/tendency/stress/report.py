"""``stress.md``: the stress run, readable: one row per family, then every collision and unhandled failure."""
from __future__ import annotations

from typing import Any

from tendency.stress.families import Family


def _num(value, fmt: str = "{:.2f}") -> str:
    return "-" if value is None else fmt.format(value)


def _rate(value) -> str:
    """A rate bound as a percentage with three significant digits (0.00994 -> 0.994 %)."""
    return "-" if value is None else f"{100.0 * value:.3g} %"


def stress_markdown(stress: dict[str, Any], records: list[dict[str, Any]], agent: str, families: list[Family], *,
                    seed: int, duration_s: float, fault_rate: float) -> str:
    lines = [f"# Stress suite: `{agent}`", "",
             f"Seed {seed}; episodes of {duration_s:g} s; solver fault rate {fault_rate:g} per call (`faults` family). "
             "A collision is at fault unless the ego was hit from behind (by a follower in its lane or a car behind it changing into its lane) after holding its lane for 2 s. "
             "`at-fault rate ≤` is the exact one-sided 95 % Clopper-Pearson upper bound of the at-fault collision "
             "rate per episode.", "",
             "| family | episodes | collisions | at fault | at-fault rate ≤ (95 %) | off road | min gap [m] "
             "| retry / relaxed / emergency steps | worst step [ms] | injected faults | unhandled |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    rows = [(name, entry) for name, entry in stress["families"].items()] + [("**total**", stress["total"])]
    for name, e in rows:
        if e.get("skipped"):
            lines.append(f"| {name} | skipped: {e['skipped']} | | | | | | | | | |")
            continue
        fb = e["fallbacks"]
        lines.append(f"| {name} | {e['episodes']} | {e['collisions']} | {e['at_fault_collisions']} | "
                     f"{_rate(e.get('at_fault_rate_upper_95'))} | {e['off_road']} | "
                     f"{_num(e['min_distance_m'])} | {fb['retry']} / {fb['relaxed']} / {fb['emergency']} | "
                     f"{_num(e['worst_step_ms'], '{:.1f}')} | {e['injected_faults']['total']} | "
                     f"{e['unhandled_failures']} |")
    total = stress["total"]
    if total.get("episodes"):
        lines += ["", f"Over all {total['episodes']} episodes, with 95 % confidence (exact one-sided Clopper-Pearson "
                  f"bounds): at-fault collision rate ≤ {_rate(total.get('at_fault_rate_upper_95'))} "
                  f"({total['at_fault_collisions']} at fault; "
                  f"{total.get('at_fault_nuplan_collisions', 0)} under nuPlan's rule), collision rate ≤ "
                  f"{_rate(total.get('collision_rate_upper_95'))} ({total['collisions']} collisions) per episode."]
    lines += ["", "## Families", ""]
    for f in families:
        ranges = "; ".join(f"{k}: {v}" for k, v in f.ranges.items())
        drivers = stress["families"].get(f.name, {}).get("driver")
        lines.append(f"- `{f.name}`: {f.description} ({ranges})" + (f"; driven by: {', '.join(drivers)}" if drivers else ""))
    bad = [r for r in records if r["collided"] or r["unhandled_failures"] or r["off_road"]]
    lines += ["", "## Collisions, road departures and unhandled failures", ""]
    if not bad:
        lines.append("None.")
    for r in bad:
        what = ("at-fault collision" if r["at_fault_collision"] else "collision (not at fault)") if r["collided"] else \
            ("road departure" if r["off_road"] else "unhandled failure")
        drawn = ", ".join(f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in r["drawn"].items())
        lines.append(f"- {r['family']} #{r['index']} (traffic seed {r['seed']}): {what} at step {r['steps']}; "
                     f"drawn: {drawn or '-'}" + (f"; log: `{r['log_file']}`" if r.get("log_file") else ""))
        lines += [f"  - {u}" for u in r["unhandled"]]
    return "\n".join(lines) + "\n"

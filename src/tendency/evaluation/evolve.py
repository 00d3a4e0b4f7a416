"""``tendency evolve``: does the learned tendency get better by driving? Frozen against evolving, paired.

One model drives the same N episodes (the same episode seeds) twice:

- **frozen** (``DIR/frozen/``): exactly ``tendency evaluate --agent tendency --checkpoint MODEL``, no learning;
- **evolving** (``DIR/evolving/``): ``tendency evaluate ... --online``: the network keeps training with SAC from
  the planner's own transitions while it drives, one network carried from episode to episode
  (:class:`~tendency.learning.policy.OnlineTendencyLearner`).

Both arms are ordinary evaluation run directories (``tendency compare`` pairs them). ``DIR/evolve.json`` and
``DIR/evolve.md`` hold the per-episode mean speeds, the paired difference per episode, the last (up to) 10
episodes' paired mean difference ± standard error, both arms' collisions and the learner's counters;
``DIR/evolve.png`` / ``.svg`` draw the curve; ``DIR/model/`` is the evolved network as a model directory (the
pickle-free ``policy.zip`` of ``tendency export-model``).

Resumable: after every evolving episode ``DIR/checkpoint.zip`` (a training checkpoint of
:mod:`tendency.learning.harness.checkpoint`: weights, optimiser states, replay buffer, RNG states, the learner's
counters) is written atomically. The same command on ``DIR`` again keeps the frozen episodes already there and
restarts the evolving arm from the checkpoint after its last finished episode; an episode log written after
that checkpoint (a kill between the two writes) is driven again. The episodes are deterministic in their
seeds and the learner in its RNG states, so the result is that of an uninterrupted run.
"""
from __future__ import annotations

import json
import math
import pathlib
import shutil
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

from tendency.errors import ConfigError
from tendency.learning.harness import checkpoint as ckpt
from tendency.names import MAX_EPISODES, TENDENCY
from tendency.outdir import check_writable, write_atomically
from tendency.episodes import EpisodeLog
from tendency.evaluation.agents import AgentFlags, evaluation_agent
from tendency.evaluation.runner import METRICS_FILE, evaluate
from tendency.learning.harness.sac import (describe_sac, load_sac, replay_buffer_arrays, restore_replay_buffer,
                                           sac_weights)
from tendency.learning.harness.seed_checkpoint import restore_rng, rng_state
from tendency.learning.harness.summary import SUMMARY
from tendency.learning.policy import OnlineTendencyLearner, resolve_checkpoint
from tendency.reporting.evolve import draw_evolve
from tendency.resolve import read_config_sections
from tendency.scenarios import SCENARIOS, make_scenario

SPEC_FILE = "evolve.yaml"  # the command's settings, written first: what a rerun is checked against
REPORT_JSON = "evolve.json"
REPORT_MD = "evolve.md"
FIGURE = "evolve"  # .png and .svg
CHECKPOINT = "checkpoint.zip"
MODEL_DIR = "model"
FROZEN, EVOLVING = "frozen", "evolving"
LAST_EPISODES = 10  # the paired difference is judged on the last this many episodes (all, if fewer)


@dataclass(frozen=True)
class EvolveSpec:
    """The settings of one ``tendency evolve`` command."""

    model: pathlib.Path  # --from: whatever --checkpoint accepts
    scenario: str
    episodes: int
    seed: int
    variant: str = "default"
    simulator: str | None = None
    config: pathlib.Path | None = None
    duration_s: float | None = None

    def record(self) -> dict[str, Any]:
        return {"command": "evolve", "from": str(self.model), "scenario": self.scenario, "variant": self.variant,
                "simulator": self.simulator, "config": str(self.config) if self.config else None,
                "config_sections": self.sections(), "episodes": self.episodes, "seed": self.seed,
                "duration_s": self.duration_s}

    def sections(self) -> dict[str, Any]:
        return dict(read_config_sections(self.config)) if self.config else {}

    def scenario_settings(self) -> dict[str, Any]:
        return {"simulator": self.simulator} if self.simulator is not None else {}


@dataclass
class Prepared:
    """Everything checked and built before anything is written."""

    spec: EvolveSpec
    out: pathlib.Path
    frozen: Any  # EvaluationAgent
    evolving: Any  # EvaluationAgent, its tendency source an OnlineTendencyLearner
    resume: ckpt.Checkpoint | None = None
    notes: list[str] = field(default_factory=list)


def check_spec(spec: EvolveSpec) -> None:
    """The flags that need no model: scenario, simulator, episode count (one line each)."""
    if not 1 <= spec.episodes <= MAX_EPISODES:
        raise ConfigError(f"--episodes: must be >= 1 and <= {MAX_EPISODES}, got {spec.episodes}")
    known = SCENARIOS.get(spec.scenario)
    if known is None:
        raise ConfigError(f"--scenario: unknown scenario '{spec.scenario}'; allowed: {', '.join(sorted(SCENARIOS))}")
    if "replay" in known.simulators:
        live = sorted(n for n, s in SCENARIOS.items() if "replay" not in s.simulators)
        raise ConfigError(f"--scenario {spec.scenario}: replays recorded traffic, which does not react, so there is "
                          f"nothing to learn online from; allowed: {', '.join(live)}")
    if spec.simulator is not None and spec.simulator not in known.simulators:
        raise ConfigError(f"--simulator: '{spec.simulator}' does not run {spec.scenario}; "
                          f"allowed: {', '.join(known.simulators)}")


def prepare(spec: EvolveSpec, out: pathlib.Path) -> Prepared:
    """Check the command, the model against the traffic and ``out`` (new, or this command's unfinished run);
    build both arms' agents. Writes nothing."""
    check_spec(spec)
    out = pathlib.Path(out)
    check_writable(out)
    record = spec.record()  # reads --config: a bad file is refused here
    resume = _check_out(out, record)
    resolve_checkpoint(spec.model, flag="--from")  # a missing or unreadable model names the flag
    built = {}
    for arm, online in ((FROZEN, False), (EVOLVING, True)):
        flags = AgentFlags(agent=TENDENCY, checkpoint=spec.model, online=online, seed=spec.seed)
        built[arm] = evaluation_agent(flags, scenario=spec.scenario, variant=spec.variant,
                                      duration_s=spec.duration_s, scenario_settings=spec.scenario_settings(),
                                      sections=spec.sections())
    if not isinstance(built[EVOLVING].learned.learner, OnlineTendencyLearner):
        raise ConfigError(f"--from '{spec.model}': this traffic is driven through a lane window, which does not "
                          f"learn online")
    checkpoint = None
    if resume:
        checkpoint = ckpt.read_checkpoint(out / CHECKPOINT)
        done = checkpoint.progress.get("episodes_done")
        if not isinstance(done, int) or not 1 <= done <= spec.episodes:
            raise ConfigError(f"--out '{out}': {CHECKPOINT} records {done!r} finished episodes of {spec.episodes}; "
                              f"choose a new directory")
    notes = list(dict.fromkeys([*built[FROZEN].notes, *built[EVOLVING].notes]))
    planner = built[EVOLVING].planner_config
    if planner.step_budget_ms is not None and planner.step_budget_clock == "wall":
        notes.append("planner.step_budget_ms on the wall clock: which plans finish depends on the machine's load, "
                     "so a rerun (or a resumed run) may differ")
    return Prepared(spec=spec, out=out, frozen=built[FROZEN], evolving=built[EVOLVING], resume=checkpoint,
                    notes=notes)


def _check_out(out: pathlib.Path, record: dict[str, Any]) -> bool:
    """``out`` is new or empty (False), or an unfinished run of this very command (True: its checkpoint, if
    any, is continued); anything else is refused."""
    if not out.is_dir() or not any(out.iterdir()):
        return False
    spec_file = out / SPEC_FILE
    if not spec_file.is_file():
        raise ConfigError(f"--out '{out}' already exists and is not empty; choose a new directory")
    try:
        stored = yaml.safe_load(spec_file.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"--out '{out}': unreadable {SPEC_FILE} ({exc}); choose a new directory") from None
    mine = yaml.safe_load(yaml.safe_dump(record, sort_keys=False))
    if not isinstance(stored, dict) or stored.get("command") != "evolve":
        raise ConfigError(f"--out '{out}' already exists and is not empty; choose a new directory")
    for key in [*mine, *(k for k in stored if k not in mine)]:
        if mine.get(key) != stored.get(key):
            raise ConfigError(f"--out '{out}' holds a `tendency evolve` run of other settings ({key}: "
                              f"{stored.get(key)!r} there, {mine.get(key)!r} here); rerun its own command or "
                              f"choose a new directory")
    if (out / REPORT_JSON).is_file():
        raise ConfigError(f"--out '{out}' holds a finished `tendency evolve` run; choose a new directory")
    return (out / CHECKPOINT).is_file()


# --- running ---------------------------------------------------------------------------------------------
def run(prepared: Prepared, *, on_episode=None, on_arm=None) -> dict[str, Any]:
    """Drive both arms (continuing an unfinished run), save the evolved model, write the report; return it.
    ``on_episode(arm, k, log)`` after each episode driven, ``on_arm(arm, already_done)`` before each arm."""
    spec, out = prepared.spec, prepared.out
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    if not (out / SPEC_FILE).is_file():
        write_atomically(out / SPEC_FILE, yaml.safe_dump(spec.record(), sort_keys=False))
    # config.yaml entries before the learner's counters are restored: a resumed run records what a new one does
    extras = {arm: _config_entries(prepared, arm) for arm in (FROZEN, EVOLVING)}
    _drive(prepared, FROZEN, prepared.frozen, extras[FROZEN], on_episode, on_arm)
    learner = prepared.evolving.learned.learner
    progress = _restore(prepared, learner)
    _drive(prepared, EVOLVING, prepared.evolving, extras[EVOLVING], on_episode, on_arm, learner=learner,
           progress=progress)
    _save_model(prepared, learner, progress)
    logs = {arm: [EpisodeLog.load(out / arm / "episodes" / f"episode_{k:03d}.npz") for k in range(spec.episodes)]
            for arm in (FROZEN, EVOLVING)}
    report = build_report(spec, logs, progress, learner, prepared.frozen.learned.resolved.record())
    report["wall_time_s"] = time.perf_counter() - started  # of this invocation (a resumed run: its part)

    draw_evolve(report, out / FIGURE)
    write_atomically(out / REPORT_MD, report_markdown(report))
    write_atomically(out / REPORT_JSON, json.dumps(report, indent=2))
    return report


def _config_entries(prepared: Prepared, arm: str) -> dict[str, Any]:
    setup, spec = getattr(prepared, arm), prepared.spec
    return {**setup.config_entries(), "config_file": str(spec.config) if spec.config else None,
            "evolve": {"arm": arm}}


def _drive(prepared: Prepared, arm: str, setup, extra: dict[str, Any], on_episode, on_arm, *, learner=None,
           progress: dict[str, Any] | None = None) -> None:
    """One arm through ``evaluation.runner.evaluate`` (which continues an unfinished run directory)."""
    spec, out = prepared.spec, prepared.out / arm
    if (out / METRICS_FILE).is_file():  # finished (a resumed run): its episodes are on disk
        if on_arm:
            on_arm(arm, spec.episodes)
        return
    done = progress["episodes_done"] if progress is not None else None
    if done is not None:  # the evolving arm: logs after the checkpoint's episode are driven again
        for stale in (out / "episodes").glob("episode_*.npz"):
            if int(stale.stem.split("_")[1]) >= done:
                stale.unlink()
    if on_arm:
        on_arm(arm, done if done is not None else _logs_on_disk(out))
    config = setup.scenario_config
    env = make_scenario(spec.scenario, config.variant, config=config)

    def episode_done(k, ep):
        if learner is not None:
            learner.end_episode()  # the hindsight rule's waiting transitions belong to this episode
            progress["episodes_done"] = k + 1
            progress["updates"].append(learner.updates)
            progress["transitions"].append(learner.transitions)
            _save_checkpoint(prepared, learner, progress)
        if on_episode:
            on_episode(arm, k, ep)

    try:
        evaluate(agent=setup.agent, env=env, scenario_config=config, planner_config=setup.planner_config,
                 episodes=spec.episodes, seed=spec.seed, out=out, extra_config=extra, on_episode=episode_done,
                 final_entries=setup.metrics_entries)
    finally:
        env.close()


def _logs_on_disk(out: pathlib.Path) -> int:
    return len(list((out / "episodes").glob("episode_*.npz"))) if (out / "episodes").is_dir() else 0


def _restore(prepared: Prepared, learner) -> dict[str, Any]:
    """Put the evolving arm's learner where the checkpoint left it (network, optimisers, replay buffer, RNG
    states, counters), or seed it afresh; returns the run's progress record."""
    import torch
    from stable_baselines3.common.logger import Logger

    state, seed = prepared.resume, prepared.spec.seed
    if state is None:  # as `evaluate --online` seeds it; the frozen arm ran in between
        torch.manual_seed(seed)
        learner.model.set_random_seed(seed)
        return {"episodes_done": 0, "updates": [], "transitions": []}
    where = f"checkpoint '{state.path}'"
    model = load_sac(state.model.description, state.model.weights, where=where)
    restore_replay_buffer(model, state.replay_buffer, state.replay_buffer_info, where)
    model.set_logger(Logger(folder=None, output_formats=[]))
    progress = state.progress
    try:
        learner.updates, learner.transitions = int(progress["updates"][-1]), int(progress["transitions"][-1])
        learner.initial_buffer = int(progress["initial_buffer"])
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: unusable progress record ({exc})") from None
    learner.model = model
    restore_rng(model, state.rng, where=f"{where} rng.json")
    return {"episodes_done": int(progress["episodes_done"]), "updates": list(progress["updates"]),
            "transitions": list(progress["transitions"])}


def _evolved_meta(prepared: Prepared, learner, progress: dict[str, Any]) -> dict[str, Any]:
    """The source model's meta.json with an ``evolved`` record: what it drove and learned from since."""
    spec, source = prepared.spec, prepared.evolving.learned.resolved
    meta = {k: v for k, v in source.meta.items() if k not in ("format", "version")}
    meta["evolved"] = {"from": str(source.path), "scenario": spec.scenario,
                       "variant": prepared.evolving.scenario_config.variant,
                       "simulator": prepared.evolving.scenario_config.simulator, "seed": spec.seed,
                       "episodes": progress["episodes_done"], "of_episodes": spec.episodes,
                       "transitions": learner.transitions, "updates": learner.updates,
                       "initial_buffer": learner.initial_buffer}
    return meta


def _saved_model(model) -> ckpt.SavedModel:
    return ckpt.SavedModel(description=describe_sac(model), weights=sac_weights(model))


def _save_checkpoint(prepared: Prepared, learner, progress: dict[str, Any]) -> None:
    model = learner.model
    ckpt.write_checkpoint(prepared.out / CHECKPOINT, meta=_evolved_meta(prepared, learner, progress),
                          model=_saved_model(model), replay_buffer=replay_buffer_arrays(model),
                          env_state=json.dumps({"kind": "evolve", "between_episodes": True}).encode(),
                          rng=rng_state(model),
                          progress={**progress, "initial_buffer": learner.initial_buffer})


def _save_model(prepared: Prepared, learner, progress: dict[str, Any]) -> None:
    """``DIR/model/``: the evolved network as ``tendency export-model`` writes a model directory."""
    model_dir = prepared.out / MODEL_DIR
    model_dir.mkdir(exist_ok=True)
    ckpt.write_policy(model_dir / ckpt.POLICY_FILENAME, meta=_evolved_meta(prepared, learner, progress),
                      model=_saved_model(learner.model))
    summary = prepared.evolving.learned.resolved.path.parent / SUMMARY  # the training it started from
    if summary.is_file():
        shutil.copyfile(summary, model_dir / SUMMARY)


# --- the report ------------------------------------------------------------------------------------------
def paired_difference(diff: np.ndarray) -> dict[str, Any]:
    """Mean ± standard error (sample std / sqrt n) of paired per-episode differences, and whether the mean is
    more than two standard errors above zero (None with one episode: no error to judge by)."""
    n = int(diff.size)
    mean = float(np.mean(diff)) if n else float("nan")
    se = float(np.std(diff, ddof=1) / math.sqrt(n)) if n >= 2 else None
    return {"episodes": n, "mean_mps": mean, "se_mps": se,
            "above_2se": (bool(mean > 2 * se) if se is not None else None),
            "faster": int(np.sum(diff > 0))}


def _arm_totals(logs) -> dict[str, Any]:
    summaries = [log.summary() for log in logs]
    speeds = np.array([s["mean_speed_mps"] for s in summaries])
    gaps = [s["min_distance_m"] for s in summaries if np.isfinite(s["min_distance_m"])]
    return {"mean_speed_mps": float(np.mean(speeds)), "collisions": int(sum(s["collided"] for s in summaries)),
            "at_fault_collisions": int(sum(s["at_fault_collision"] for s in summaries)),
            "at_fault_nuplan_collisions": int(sum(s["at_fault_nuplan_collision"] for s in summaries)),
            "off_road": int(sum(s["off_road"] for s in summaries)),
            "emergency_steps": int(sum(s["emergency_steps"] for s in summaries)),
            "min_distance_m": float(min(gaps)) if gaps else None}


def build_report(spec: EvolveSpec, logs: dict[str, list], progress: dict[str, Any], learner,
                 source: dict[str, Any]) -> dict[str, Any]:
    """evolve.json's content (everything but the wall time is a function of the command)."""
    frozen = [log.summary() for log in logs[FROZEN]]
    evolving = [log.summary() for log in logs[EVOLVING]]
    episodes = []
    for k, (f, e) in enumerate(zip(frozen, evolving)):
        episodes.append({"episode": k, "seed": f["seed"], "frozen_mps": f["mean_speed_mps"],
                         "evolving_mps": e["mean_speed_mps"],
                         "difference_mps": e["mean_speed_mps"] - f["mean_speed_mps"],
                         "frozen_collided": f["collided"], "evolving_collided": e["collided"],
                         "updates_after": progress["updates"][k], "transitions_after": progress["transitions"][k]})
    diff = np.array([row["difference_mps"] for row in episodes])
    last = min(LAST_EPISODES, len(episodes))
    return {
        "command": spec.record(),
        "model": source,  # the checkpoint record of the model both arms start from
        "episodes": episodes,
        "frozen": _arm_totals(logs[FROZEN]),
        "evolving": _arm_totals(logs[EVOLVING]),
        "all_episodes": paired_difference(diff),
        "last_episodes": paired_difference(diff[-last:]),
        "learner": {"initial_buffer": learner.initial_buffer, "transitions": learner.transitions,
                    "updates": learner.updates, "first_update_at_buffer": learner.first_update_at,
                    "gradient_steps_per_update": int(learner.model.gradient_steps),
                    "train_freq": int(learner.model.train_freq.frequency),
                    "batch_size": int(learner.model.batch_size)},
        "outputs": {"frozen": FROZEN, "evolving": EVOLVING, "model": MODEL_DIR, "checkpoint": CHECKPOINT,
                    "figure": [f"{FIGURE}.png", f"{FIGURE}.svg"]},
    }


def report_markdown(r: dict[str, Any]) -> str:
    c, f, e = r["command"], r["frozen"], r["evolving"]
    last, everything = r["last_episodes"], r["all_episodes"]

    def pm(d):
        se = "n/a" if d["se_mps"] is None else f"{d['se_mps']:.3f}"
        verdict = {True: "yes", False: "no", None: "n/a (one episode)"}[d["above_2se"]]
        return f"{d['mean_mps']:+.3f} ± {se} m/s over {d['episodes']} episodes (> 2 s.e.: {verdict}; " \
               f"evolving faster in {d['faster']})"

    sim = f", simulator {c['simulator']}" if c["simulator"] else ""
    lines = [f"# Self-evolution: {c['scenario']} ({c['variant']}{sim}), {c['episodes']} episodes, seed {c['seed']}",
             "", f"Model: `{c['from']}`" + (f"; config: `{c['config']}`" if c["config"] else ""), "",
             f"- **last {last['episodes']} episodes, evolving − frozen (paired): {pm(last)}**",
             f"- all episodes: {pm(everything)}",
             f"- mean speed: frozen {f['mean_speed_mps']:.3f} m/s, evolving {e['mean_speed_mps']:.3f} m/s",
             f"- collisions: frozen {f['collisions']} ({f['at_fault_collisions']} at fault), evolving "
             f"{e['collisions']} ({e['at_fault_collisions']} at fault); off road: {f['off_road']} / {e['off_road']}",
             f"- online learner: {r['learner']['transitions']} transitions, {r['learner']['updates']} gradient "
             f"steps (updates from {r['learner']['first_update_at_buffer']} transitions in the buffer; "
             f"{r['learner']['initial_buffer']} there at the start)", "",
             "| episode | seed | frozen [m/s] | evolving [m/s] | difference | collisions (f / e) | updates after |",
             "| ---: | ---: | ---: | ---: | ---: | :---: | ---: |"]
    for row in r["episodes"]:
        lines.append(f"| {row['episode']} | {row['seed']} | {row['frozen_mps']:.3f} | {row['evolving_mps']:.3f} | "
                     f"{row['difference_mps']:+.3f} | {int(row['frozen_collided'])} / {int(row['evolving_collided'])}"
                     f" | {row['updates_after']} |")
    lines += ["", f"Figure: `{FIGURE}.png`. Run directories: `{FROZEN}/`, `{EVOLVING}/` (`tendency compare "
              f"{EVOLVING} --baseline {FROZEN}`); evolved model: `{MODEL_DIR}/`.", ""]
    return "\n".join(lines)

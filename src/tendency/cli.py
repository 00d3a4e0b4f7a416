"""Command-line interface: ``tendency scenarios | evaluate | train | export-model | compare | plot | reproduce | stress | falsify | evolve``.

Bad input never produces a traceback: one line on stderr naming the problem and the allowed values,
exit code 2, and nothing already on disk is touched.
"""
from __future__ import annotations

import argparse
import logging
import math
import pathlib
import signal
import sys

from tendency.errors import ConfigError, TendencyError
from tendency.names import (END_TO_END, EVALUATED_AGENTS, LEARNED_AGENTS, MAX_SEED, STRESSED_AGENTS,
                             TENDENCY)
from tendency.prediction.motion import LATERAL_PREDICTIONS
from tendency.reproduce.plan import PRESETS
from tendency.stress.families import DEFAULT_FAULT_RATE, FAMILIES as STRESS_FAMILIES, STRESS_DURATION_S

EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (no usage dump) and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got '{text}'")
    return value




def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer seed in [0, {MAX_SEED}], got '{text}'") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected an integer seed in [0, {MAX_SEED}], got '{text}'")
    return value


def _tendency_value(text: str) -> float | str:
    if text == "greedy":
        return text
    try:
        return _finite_float(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a number in [-1, 1] or 'greedy', got '{text}'") from None


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tendency", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sub.add_parser("scenarios", help="list scenarios with one-line descriptions")

    ev = sub.add_parser("evaluate", help="evaluate an agent in a scenario")
    ev.add_argument("--agent", default=None, choices=EVALUATED_AGENTS, help="the agent (required unless --case)")
    ev.add_argument("--scenario", default=None, help="scenario name (see `tendency scenarios`; required unless --case)")
    ev.add_argument("--case", type=pathlib.Path, default=None, metavar="FILE",
                    help="replay a `tendency falsify` case file (JSON) bit for bit: its agent, checkpoint, planner, "
                         "scenario, parameters and seeds; --checkpoint or a --config `planner:` section go over it")
    ev.add_argument("--variant", default="default", help="scenario variant (default: %(default)s)")
    ev.add_argument("--episodes", type=int, default=None,
                    help="number of episodes (>= 1); with --scenario commonroad at most one per recorded vehicle "
                         "tracked over the whole window (default there: all of them)")
    ev.add_argument("--seed", type=_seed, default=None, help="run seed; episode seeds derive from it (required unless --case)")
    ev.add_argument("--duration", type=_finite_float, default=None, help="episode length [s] (default: scenario's)")
    ev.add_argument("--simulator", default=None,
                    help="backend that moves the traffic: highway (highway-env, default) or sumo (dense-highway and "
                         "cut-in); --scenario commonroad replays its recording")
    ev.add_argument("--scenario-file", type=pathlib.Path, default=None,
                    help="the CommonRoad scenario (.xml or .xml.gz) of --scenario commonroad")
    ev.add_argument("--scenario-dir", type=pathlib.Path, default=None, metavar="DIR",
                    help="a folder of CommonRoad's interactive benchmark (NAME.cr.xml, NAME.sumo.cfg, "
                         "simulation_config.json) for --scenario commonroad-interactive: SUMO drives its traffic, "
                         "reacting to the ego; the episode ends at the goal region (default --episodes: 1)")
    ev.add_argument("--reactive", action="store_true",
                    help="replay only: a recorded vehicle hands over to IDM once within its braking distance of the "
                         "ego (docs/scenarios.md, Reactive replay)")
    ev.add_argument("--tendency", type=_tendency_value, default=None,
                    help="driving tendency: a constant E in [-1, 1] (-1 right, 0 middle, +1 left), or 'greedy' "
                         "(toward the neighbour lane where the interaction model gets furthest in 8 s)")
    ev.add_argument("--config", type=pathlib.Path, default=None,
                    help="YAML with optional `planner:` and `scenario:` sections overriding defaults")
    ev.add_argument("--checkpoint", type=pathlib.Path, default=None,
                    help=f"trained policy (--agent {TENDENCY} or {END_TO_END}): a training run DIR (best seed), "
                         "DIR/seed_K, a checkpoint file or an exported model (models/NAME); default: the shipped "
                         "model of the scenario and variant")
    ev.add_argument("--online", action="store_true",
                    help="keep training the tendency network (SAC) while it drives; from an exported model "
                         "with an empty replay buffer")
    ev.add_argument("--jobs", type=int, default=1,
                    help="episodes in parallel as Ray tasks on a local Ray (default: %(default)s: serial, no Ray)")
    ev.add_argument("--ray-address", default=None, metavar="ADDR",
                    help="run the episodes on the Ray cluster at ADDR (e.g. auto, or HEAD_IP:6379)")
    ev.add_argument("--out", type=pathlib.Path, required=True,
                    help="new run directory; an interrupted run of the same command there is continued "
                         "(only its missing episodes are driven)")

    tr = sub.add_parser("train", help="train the driving tendency network with SAC through the planner "
                                           "(or the end-to-end SAC baseline)")
    tr.add_argument("--agent", default=None, choices=LEARNED_AGENTS,
                    help=f"the learner (default: {TENDENCY}; {END_TO_END}: end-to-end SAC baseline, no planner)")
    tr.add_argument("--scenario", default=None, help="scenario name (see `tendency scenarios`)")
    tr.add_argument("--variant", default="default", help="scenario variant (default: %(default)s)")
    tr.add_argument("--steps", type=int, default=None, help="training steps per seed (default: 10000)")
    tr.add_argument("--seeds", type=_seed, nargs="+", default=None, help="seeds, trained one after another (default: 0)")
    tr.add_argument("--config", type=pathlib.Path, default=None,
                    help="YAML with optional features/reward/sac/training/planner/scenario sections")
    tr.add_argument("--jobs", type=int, default=1,
                    help="seeds trained in parallel as Ray tasks on a local Ray (default: 1: one after another)")
    tr.add_argument("--ray-address", default=None, metavar="ADDR",
                    help="train the seeds on the Ray cluster at ADDR (e.g. auto, or HEAD_IP:6379)")
    tr.add_argument("--out", type=pathlib.Path, default=None, help="new run directory")
    tr.add_argument("--resume", type=pathlib.Path, default=None, metavar="DIR",
                    help="continue the run in DIR from its last checkpoints")
    ex = sub.add_parser("export-model", help="write a training run's policy as a model directory "
                                             "(policy.zip + training_summary.json) for --checkpoint")
    ex.add_argument("run", type=pathlib.Path, metavar="RUN_DIR[/seed_K]",
                    help="a training run (its best seed by plateau return), a seed directory or a checkpoint file")
    ex.add_argument("--out", type=pathlib.Path, required=True, help="new model directory, e.g. models/NAME")
    cp = sub.add_parser("compare", help="evaluation runs against a baseline, paired episode by episode")
    cp.add_argument("runs", type=pathlib.Path, nargs="+", help="`tendency evaluate` run directories")
    cp.add_argument("--baseline", type=pathlib.Path, required=True, help="the run the others are compared with")
    cp.add_argument("--json", action="store_true", help="print JSON instead of a Markdown table")
    pl = sub.add_parser("plot", help="redraw the paper's figures from a run directory's episode logs")
    pl.add_argument("run", type=pathlib.Path, help="a run directory written by `tendency evaluate`")
    pl.add_argument("--episode", type=int, nargs="+", default=None, help="episode indices (default: all)")
    pl.add_argument("--out", type=pathlib.Path, default=None, help="figure directory (default: RUN/figures)")
    pl.add_argument("--force", action="store_true",
                    help="overwrite figures already in the figure directory (without it such a directory is "
                         "refused and nothing is drawn; other files there are never touched)")
    rp = sub.add_parser("reproduce", help="the paper's Section VI in one command: every agent on the same "
                                          "episodes, the table, figures, videos and report.html")
    rp.add_argument("--preset", choices=tuple(PRESETS), default="quick",
                    help="quick: 3 episodes of 30 s, all agents and figures; paper: 30 episodes of 80 s "
                         "(default: %(default)s)")
    rp.add_argument("--scenario", default="dense-highway", help="the main comparison's scenario (default: %(default)s)")
    rp.add_argument("--variant", default="paper", help="its variant (default: %(default)s)")
    rp.add_argument("--retrain", action="store_true",
                    help="train the tendency and sac-e2e models with the preset's budget instead of the shipped ones")
    rp.add_argument("--seed", type=_seed, default=0, help="run seed; every agent drives its episodes (default: 0)")
    rp.add_argument("--jobs", type=int, default=1, help="jobs (and training seeds) in parallel processes (default: 1)")
    rp.add_argument("--out", type=pathlib.Path, required=True,
                    help="the reproduction directory; the same command on it again continues where it stopped")
    st = sub.add_parser("stress", help="adversarial episode families (hard braking, cut-in/out, trucks, stalled cars, "
                                       "dense traffic, other roads, perception noise, solver faults) for one agent")
    st.add_argument("--agent", default=None, choices=STRESSED_AGENTS, help="the agent (required unless --resume)")
    st.add_argument("--checkpoint", type=pathlib.Path, default=None,
                    help=f"trained policy (--agent {TENDENCY} or {END_TO_END}); default: the shipped model of "
                         "dense-highway, paper")
    st.add_argument("--families", nargs="+", default=None, metavar="F",
                    help=f"families to run (default: all): {', '.join(STRESS_FAMILIES)}")
    st.add_argument("--episodes-per-family", type=int, default=None, help="episodes of each family (>= 1)")
    st.add_argument("--seed", type=_seed, default=None, help="run seed; every episode's draw and traffic derive from it")
    st.add_argument("--duration", type=_finite_float, default=None,
                    help=f"episode length [s] (default: {STRESS_DURATION_S:g}; >= 10)")
    st.add_argument("--fault-rate", type=_finite_float, default=None,
                    help="injected solver faults per solver call in the faults family "
                         f"(default: {DEFAULT_FAULT_RATE:g})")
    st.add_argument("--prediction", choices=LATERAL_PREDICTIONS, default=None,
                    help="the planner's lateral prediction of traffic (default: the planner's setting)")
    st.add_argument("--config", type=pathlib.Path, default=None,
                    help="YAML whose `planner:` section overrides the planner's settings")
    st.add_argument("--jobs", type=int, default=2,
                    help="episodes in parallel as Ray tasks on a local Ray (default: %(default)s; 1: serial, no Ray)")
    st.add_argument("--ray-address", default=None, metavar="ADDR",
                    help="join the Ray cluster at ADDR (e.g. auto, or HEAD_IP:6379) instead of starting a local one")
    st.add_argument("--out", type=pathlib.Path, default=None,
                    help="run directory: a new one, or a stopped run of the same command, which continues")
    st.add_argument("--resume", type=pathlib.Path, default=None, metavar="DIR",
                    help="continue the stress run in DIR with its own settings (only --jobs and --ray-address "
                         "may be given)")
    fz = sub.add_parser("falsify", help="search each stress family's parameter box (Optuna) for the episodes an "
                                        "agent handles worst; every trial a replayable case file")
    fz.add_argument("--agent", required=True, choices=STRESSED_AGENTS)
    fz.add_argument("--family", nargs="+", action="extend", default=None, metavar="F",
                    help="families to search (repeatable; default: all of them, sac-e2e: not lanes): "
                         f"{', '.join(n for n, f in STRESS_FAMILIES.items() if f.box(STRESS_DURATION_S))}")
    fz.add_argument("--budget", type=int, required=True, help="searched episodes (Optuna trials) per family (>= 1)")
    fz.add_argument("--seed", type=_seed, required=True,
                    help="run seed: the samplers' seeds and every trial's traffic, noise and fault streams")
    fz.add_argument("--sampler", default="cmaes", help="cmaes (Optuna's CMA-ES, default) or tpe")
    fz.add_argument("--batch", type=int, default=4,
                    help="trials asked, run and told together (default: %(default)s; fixes the search, whatever --jobs)")
    fz.add_argument("--duration", type=_finite_float, default=STRESS_DURATION_S,
                    help="episode length [s] (default: %(default)s; >= 10)")
    fz.add_argument("--checkpoint", type=pathlib.Path, default=None,
                    help=f"trained policy (--agent {TENDENCY} or {END_TO_END}); default: the shipped model of "
                         "dense-highway, paper")
    fz.add_argument("--config", type=pathlib.Path, default=None,
                    help="YAML whose `planner:` section overrides the planner's settings")
    fz.add_argument("--stress", type=pathlib.Path, default=None, metavar="STRESS_JSON",
                    help="a `tendency stress` run's stress.json (or its directory), set beside the search in falsify.md")
    fz.add_argument("--jobs", type=int, default=1,
                    help="a batch's episodes in parallel as Ray tasks on a local Ray (default: %(default)s: serial)")
    fz.add_argument("--out", type=pathlib.Path, required=True, help="new run directory")
    eo = sub.add_parser("evolve", help="self-evolution measured: a model drives the same episodes frozen and "
                                       "learning online (SAC), paired; the evolved model is saved")
    eo.add_argument("--from", dest="model", type=pathlib.Path, required=True, metavar="MODEL",
                    help="the tendency model to start from: whatever evaluate --checkpoint accepts (models/NAME, "
                         "a training run DIR, DIR/seed_K, a checkpoint file)")
    eo.add_argument("--scenario", required=True, help="scenario name (see `tendency scenarios`; not a replay)")
    eo.add_argument("--variant", default="default", help="scenario variant (default: %(default)s)")
    eo.add_argument("--simulator", default=None, help="highway (default) or sumo")
    eo.add_argument("--config", type=pathlib.Path, default=None,
                    help="YAML with optional `planner:` and `scenario:` sections (e.g. scenario: {n_traffic: 28})")
    eo.add_argument("--episodes", type=int, required=True, help="episodes per arm (>= 1)")
    eo.add_argument("--seed", type=_seed, required=True, help="run seed: both arms drive its episode seeds")
    eo.add_argument("--duration", type=_finite_float, default=None, help="episode length [s] (default: scenario's)")
    eo.add_argument("--out", type=pathlib.Path, required=True,
                    help="new run directory; an unfinished run of the same command there is continued")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        if args.command == "scenarios":
            return _scenarios()
        if args.command == "evaluate":
            return _evaluate(args)
        if args.command == "train":
            return _train(args)
        if args.command == "export-model":
            return _export_model(args)
        if args.command == "plot":
            return _plot(args)
        if args.command == "compare":
            return _compare(args)
        if args.command == "reproduce":
            return _reproduce(args)
        if args.command == "stress":
            return _stress(args)
        if args.command == "falsify":
            return _falsify(args)
        if args.command == "evolve":
            return _evolve(args)
    except TendencyError as exc:
        print(f"tendency: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("tendency: interrupted", file=sys.stderr)
        return 130
    return 0


def _plot(args: argparse.Namespace) -> int:
    from tendency.reporting.figures import draw_run
    from tendency.reproduce.workdir import PLAN_FILE

    if (args.run / PLAN_FILE).is_file():  # a reproduction directory: its figures, videos and report
        from tendency.reproduce import redraw

        if args.episode is not None or args.out is not None:
            raise ConfigError("--episode / --out: apply to an evaluation run; a reproduction directory's "
                              "figures show its shared episode, in DIR/figures")
        done = redraw(args.run)
        print(f"{len(done['figures'])} figures in {args.run / 'figures'}; report: {done['report']}")
        return 0
    from tendency.outdir import check_writable
    from tendency.reporting.figures import figure_paths

    out = args.out or args.run / "figures"
    if out.suffix.lower() in (".png", ".pdf", ".svg", ".jpg", ".jpeg"):
        raise ConfigError(f"--out '{out}': names a figure file; --out is the directory the figures are written to")
    planned = figure_paths(args.run, out, args.episode)  # checks the run and --episode
    check_writable(out)
    existing = [p for p in planned if p.exists()]
    if existing and not args.force:
        raise ConfigError(f"--out '{out}' already holds {len(existing)} of the {len(planned)} figures to draw "
                          f"({existing[0].name}{', ...' if len(existing) > 1 else ''}); pass --force to "
                          f"overwrite them, or choose another --out")
    written = draw_run(args.run, out, args.episode)
    replaced = f", replacing {len(existing)} that were there" if existing else ""
    print(f"tendency: wrote {len(written)} figures to {out}{replaced}", file=sys.stderr)
    print(f"{len(written)} figures in {written[0].parent}")
    return 0


def _compare(args: argparse.Namespace) -> int:
    import json

    from tendency.evaluation.compare import compare, format_table

    rows = compare(args.runs, args.baseline)
    print(json.dumps(rows, indent=2) if args.json else format_table(rows))
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from tendency import api
    from tendency.reproduce import Request
    from tendency.reproduce.jobs import TrainingInterrupted
    from tendency.reproduce.results import paper_table

    try:
        done = api.reproduce(args.preset, out=args.out, seed=args.seed, jobs=args.jobs, scenario=args.scenario,
                             variant=args.variant, retrain=args.retrain, show_progress=True)
    except (KeyboardInterrupt, TrainingInterrupted):
        request = Request(preset=args.preset, scenario=args.scenario, variant=args.variant, retrain=args.retrain,
                          seed=args.seed)
        print(f"tendency: interrupted; finished jobs are kept. Continue with: {request.command(args.out, args.jobs)}",
              file=sys.stderr)
        return 130
    print(paper_table(done.comparison).markdown())
    print(f"report: {done.report}")
    return 0


def _stress(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from tendency import api

    if args.resume is not None:
        given = [f"--{n.replace('_', '-')}" for n in ("agent", "checkpoint", "families", "episodes_per_family", "seed",
                                                      "duration", "fault_rate", "prediction", "config", "out")
                 if getattr(args, n) is not None]
        if given:
            raise ConfigError(f"--resume: continues with the run's own settings; drop {given[0]}")
        args.out = args.resume
    else:
        for flag in ("agent", "episodes_per_family", "seed", "out"):
            if getattr(args, flag) is None:
                raise ConfigError(f"--{flag.replace('_', '-')}: required (or --resume DIR)")
    bar = tqdm(total=None, desc=f"stress {args.agent or ''}".rstrip(), unit="ep", file=sys.stderr, disable=None,
               leave=False)
    counts = {"collisions": 0, "at_fault": 0, "unhandled": 0}
    done = [0]

    def on_episode(record: dict) -> None:
        done[0] += 1
        counts["collisions"] += record["collided"]
        counts["at_fault"] += record["at_fault_collision"]
        counts["unhandled"] += record["unhandled_failures"]
        bar.set_postfix(counts)
        bar.update()
        if bar.disable:  # no terminal (a log file): one line per episode instead of the bar
            print(f"tendency stress: {done[0]} done; {record['family']} #{record['index']}: {record['end_reason']}, "
                  f"min gap {record['min_distance_m']:.2f} m ({counts})", file=sys.stderr, flush=True)

    try:
        if args.resume is not None:
            result = api.resume_stress(args.resume, jobs=args.jobs, ray_address=args.ray_address,
                                       on_episode=on_episode)
        else:
            result = api.stress(args.agent, args.families, episodes_per_family=args.episodes_per_family,
                                seed=args.seed, out=args.out, jobs=args.jobs, ray_address=args.ray_address,
                                checkpoint=args.checkpoint, duration=args.duration, fault_rate=args.fault_rate,
                                prediction=args.prediction, config=args.config, on_episode=on_episode)
    except KeyboardInterrupt:
        bar.close()
        if not (args.out / "config.yaml").is_file():  # stopped before the run began: nothing to continue
            raise
        print(f"tendency: interrupted; finished episodes are kept. Continue with: tendency stress --resume {args.out}",
              file=sys.stderr)
        return 130
    bar.close()
    print((args.out / "stress.md").read_text().split("\n## Families")[0].rstrip())
    total = result.total
    print(f"\n{total['episodes']} episodes: {total['collisions']} collisions ({total['at_fault_collisions']} at fault), "
          f"{total['unhandled_failures']} unhandled failures; run directory: {args.out}")
    return 0


def _falsify(args: argparse.Namespace) -> int:
    from tendency import api

    def on_trial(r: dict) -> None:
        print(f"tendency falsify: {r['family']} trial {r['trial']}: {r['end_reason']}, objective {r['objective']:.2f}",
              file=sys.stderr, flush=True)

    result = api.falsify(args.agent, args.family, budget=args.budget, seed=args.seed, out=args.out, jobs=args.jobs,
                         checkpoint=args.checkpoint, duration=args.duration, sampler=args.sampler, batch=args.batch,
                         stress=args.stress, config=args.config, on_trial=on_trial)
    print((args.out / "falsify.md").read_text().split("\n## Worst")[0].rstrip())
    total = result.total
    print(f"\n{total['episodes']} episodes: {total['collisions']} collisions ({total['at_fault_collisions']} at fault), "
          f"{total['unhandled_failures']} unhandled failures; cases in {args.out / 'cases'}")
    return 0


def _evaluate_case(args: argparse.Namespace) -> int:
    """``evaluate --case FILE``: drive a falsified case again and say whether it reproduced the recorded one."""
    from tendency.outdir import check_out_dir
    from tendency.resolve import read_config_sections
    from tendency.stress.falsify import read_case, replay_case, write_replay
    from tendency.stress.families import BASE_SCENARIO

    case = read_case(args.case)
    if args.agent is not None and args.agent != case["agent"]:
        raise ConfigError(f"--agent: the case was driven by '{case['agent']}'; drop --agent or pass {case['agent']}")
    if args.scenario is not None and args.scenario != BASE_SCENARIO[0]:
        raise ConfigError(f"--scenario: a case drives {BASE_SCENARIO[0]}; drop --scenario")
    if args.variant not in ("default", BASE_SCENARIO[1]):
        raise ConfigError(f"--variant: a case drives {BASE_SCENARIO[0]}, {BASE_SCENARIO[1]}; drop --variant")
    for flag, given in (("--seed", args.seed is not None and args.seed != case["run_seed"]),
                        ("--duration", args.duration is not None and args.duration != case["duration_s"]),
                        ("--episodes", args.episodes not in (None, 1))):
        if given:
            raise ConfigError(f"{flag}: the case fixes it; drop {flag}")
    for flag, given in (("--simulator", args.simulator), ("--scenario-file", args.scenario_file),
                        ("--scenario-dir", getattr(args, "scenario_dir", None)), ("--reactive", args.reactive),
                        ("--tendency", args.tendency), ("--online", args.online), ("--jobs", args.jobs != 1),
                        ("--ray-address", args.ray_address)):
        if given:
            raise ConfigError(f"{flag}: does not apply to --case (one episode, as the case recorded it)")
    if args.checkpoint is not None and case["agent"] not in (TENDENCY, END_TO_END):
        raise ConfigError(f"--checkpoint: only applies to a case of {TENDENCY} or {END_TO_END}")
    planner = dict(read_config_sections(args.config, ("planner",)).get("planner") or {}) if args.config else {}
    check_out_dir(args.out)
    replay = replay_case(case, checkpoint=str(args.checkpoint) if args.checkpoint else None, planner=planner)
    write_replay(args.case, case, replay, args.out)
    for note in replay.notes:
        print(f"tendency: note: {note}", file=sys.stderr)
    r = replay.record
    what = ("at-fault collision" if r["at_fault_collision"] else "collision (not at fault)") if r["collided"] else \
        r["end_reason"]
    print(f"{case['family']} trial {case['trial']} ({case['agent']}): {what} after {r['steps']} steps, min gap "
          f"{r['min_distance_m']:.3f} m, objective {r['objective']:.3f}")
    if replay.differences:
        print("differs from the case: " + "; ".join(f"{k}: {a} -> {b}" for k, (a, b) in replay.differences.items()))
    else:
        print("reproduced the case exactly (same ego trajectory and outcome)")
    print(f"run directory: {args.out}")
    return 0


def _scenarios() -> int:
    from tendency.scenarios import SCENARIOS

    width = max(len(n) for n in SCENARIOS)
    for name, spec in SCENARIOS.items():
        variants = ", ".join(spec.variants)
        print(f"{name:<{width}}  {spec.description}  [variants: {variants}]")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from tendency import api
    from tendency.evaluation.metrics import emergency_warning

    if args.case is not None:
        return _evaluate_case(args)
    for flag in ("agent", "scenario", "seed"):
        if getattr(args, flag) is None:
            raise ConfigError(f"--{flag}: required (or --case FILE)")
    bar = tqdm(total=args.episodes, desc=f"{args.agent} on {args.scenario}", unit="ep", file=sys.stderr,
               disable=None, leave=False)

    def on_episode(k: int, summary: dict) -> None:
        bar.set_postfix(collided=summary["collided"], speed=f"{summary['mean_speed_mps']:.2f}",
                        fallbacks=summary["fallbacks"])
        bar.update()

    def on_resume(done: int, episodes: int) -> None:
        print(f"tendency: note: continuing the unfinished evaluation in {args.out}: {done} of {episodes} "
              f"episodes are there; driving the other {episodes - done}", file=sys.stderr)
        bar.update(done)

    def on_note(text: str) -> None:
        print(f"tendency: note: {text}", file=sys.stderr)

    scenario_files = {k: v for k, v in (("scenario_file", args.scenario_file), ("scenario_dir", args.scenario_dir),
                                        ("reactive", args.reactive)) if v}
    sigterm = _sigterm_as_interrupt()  # a kill stops as Ctrl-C does: the finished episodes stay, with the hint
    try:
        result = api.evaluate(args.agent, args.scenario, args.variant, episodes=args.episodes,
                              duration=args.duration, seed=args.seed, out=args.out, config=args.config,
                              jobs=args.jobs, ray_address=args.ray_address, tendency=args.tendency,
                              checkpoint=args.checkpoint, online=args.online, simulator=args.simulator,
                              on_episode=on_episode, on_resume=on_resume, on_note=on_note, **scenario_files)
    except KeyboardInterrupt:
        bar.close()
        if not (args.out / "config.yaml").exists():
            raise
        hint = ("an online evaluation cannot be continued" if args.online
                else "continue with the same command")
        print(f"tendency: interrupted; the finished episodes are kept in {args.out}; {hint}", file=sys.stderr)
        return 130
    finally:
        if sigterm is not None:
            signal.signal(signal.SIGTERM, sigterm)
    bar.close()
    _print_summary(result.metrics, args.out)
    if (warning := emergency_warning(result.metrics)) is not None:
        print(f"tendency: warning: {warning}", file=sys.stderr)
    return 0


def _evolve(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from tendency import api

    bars: dict = {}

    def on_arm(arm: str, done: int) -> None:
        if done:
            print(f"tendency: note: {arm}: {done} of {args.episodes} episodes already in {args.out}", file=sys.stderr)
        bars[arm] = tqdm(total=args.episodes, initial=done, desc=arm, unit="ep", file=sys.stderr, disable=None,
                         leave=False)

    def on_episode(arm: str, k: int, summary: dict) -> None:
        bars[arm].set_postfix(speed=f"{summary['mean_speed_mps']:.2f}", collided=summary["collided"])
        bars[arm].update()

    sigterm = _sigterm_as_interrupt()
    try:
        report = api.evolve(args.model, args.scenario, args.variant, episodes=args.episodes, seed=args.seed,
                            out=args.out, simulator=args.simulator, config=args.config, duration=args.duration,
                            on_episode=on_episode, on_arm=on_arm,
                            on_note=lambda text: print(f"tendency: note: {text}", file=sys.stderr))
    except KeyboardInterrupt:
        print(f"tendency: interrupted; continue with the same command (finished episodes are kept in {args.out})",
              file=sys.stderr)
        return 130
    finally:
        for bar in bars.values():
            bar.close()
        if sigterm is not None:
            signal.signal(signal.SIGTERM, sigterm)
    last, f, e = report["last_episodes"], report["frozen"], report["evolving"]
    se = "n/a" if last["se_mps"] is None else f"{last['se_mps']:.3f}"
    print(f"frozen {f['mean_speed_mps']:.3f} m/s, evolving {e['mean_speed_mps']:.3f} m/s; last {last['episodes']} "
          f"episodes paired: {last['mean_mps']:+.3f} ± {se} m/s; collisions {f['collisions']} / {e['collisions']}; "
          f"{report['learner']['updates']} updates")
    print(f"run directory: {args.out}")
    return 0


def _sigterm_as_interrupt():
    """Make SIGTERM raise KeyboardInterrupt (as Ctrl-C); returns the handler to restore (None: not the main
    thread, nothing changed)."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    try:
        return signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # signal handlers can only be set in the main thread
        return None


def _export_model(args: argparse.Namespace) -> int:
    from tendency.models import SHIPPED, export_model

    resolved = export_model(args.run, args.out)
    meta = resolved.meta
    print(f"exported the {meta.get('agent', TENDENCY)} policy of {resolved.path} (seed {resolved.seed}, "
          f"step {meta.get('step')}; {resolved.selection}) to {args.out}")
    default = SHIPPED.get((meta.get("agent", TENDENCY), meta.get("scenario"), meta.get("variant")))
    if default is not None and default != args.out.name:
        print(f"tendency: note: `tendency evaluate` uses models/{default} by default for {meta.get('scenario')}, "
              f"{meta.get('variant')}", file=sys.stderr)
    return 0


def _train(args: argparse.Namespace) -> int:
    from tendency import api

    if args.resume is not None:
        given = [f"--{n}" for n in ("agent", "scenario", "steps", "seeds", "config", "out")
                 if getattr(args, n) is not None]
        if given:
            raise ConfigError(f"--resume: continues with the run's own settings; drop {given[0]}")
        out = args.resume
        result = api.resume_training(out, jobs=args.jobs, ray_address=args.ray_address, show_progress=True)
    else:
        if args.scenario is None:
            raise ConfigError("--scenario: required (or --resume DIR)")
        if args.out is None:
            raise ConfigError("--out: required (or --resume DIR)")
        out = args.out
        result = api.train(args.scenario, args.variant, steps=args.steps,
                           seeds=tuple(args.seeds) if args.seeds is not None else (0,), out=out, config=args.config,
                           agent=args.agent or TENDENCY, jobs=args.jobs, ray_address=args.ray_address,
                           show_progress=True)
    if result.interrupted:
        print(f"tendency: interrupted; checkpoints saved. Continue with: tendency train --resume {out}",
              file=sys.stderr)
        return 130
    _print_training(result.summaries, out)
    return 0


def _print_training(summaries: dict, out: pathlib.Path) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="training", show_header=True)
    for col in ("seed", "steps", "min", "episodes", "coll.", "fallb.", "converged", "plateau"):
        table.add_column(col, justify="right")
    for seed, s in sorted(summaries.items()):
        conv = s["steps_to_converge"]
        table.add_row(str(seed), str(s["steps"]), f"{s['wall_time_s'] / 60:.1f}", str(s["episodes"]),
                      str(s["collisions"]), str(s.get("fallbacks", "-")), "-" if conv is None else str(conv),
                      "-" if s["plateau_return"] is None else f"{s['plateau_return']:.1f}")
    console = Console()
    console.print(table)
    console.print(f"run directory: {out}")


def _print_summary(m: dict, out: pathlib.Path) -> None:
    from rich.console import Console
    from rich.table import Table

    p = m["planner"]
    title = f"{m['agent']} on {m['scenario']}" + (f" ({m['variant']})" if m["variant"] != "default" else "")
    table = Table(title=title, show_header=True)
    table.add_column("metric")
    table.add_column("value", justify="right")
    rows = [
        ("episodes", f"{m['episodes']}"),
        ("collision rate", f"{100 * m['collision_rate']:.1f} %  ({m['collisions']})"),
        ("completion rate", f"{100 * m['completion_rate']:.1f} %"),
        ("mean speed", f"{m['mean_speed_mps']:.2f} ± {m['speed_std_mps']:.2f} m/s"),
        ("min bumper gap", f"{m['min_distance_m']:.2f} m"),
        ("time in lane (R→L)", " / ".join(f"{100 * x:.0f}%" for x in m["time_in_lane"])),
        ("solve time median / p95 / max", f"{p['median_ms']:.1f} / {p['p95_ms']:.1f} / {p['max_ms']:.1f} ms"),
        ("fallback steps", f"{p['fallbacks']} of {m['steps']}  {p['rungs']}"),
        ("solver failures (handled)", f"{p['failures']}"),
    ]
    rows.insert(2, ("at-fault collisions (ours / nuPlan's rule)",
                    f"{m['at_fault_collisions']} / {m.get('at_fault_nuplan_collisions', 0)}"))
    if "human" in m:  # a replay: paired with the recorded drivers the ego replaced
        h, d = m["human"], m["speed_vs_human_mps"]
        rows[5:5] = [("human mean speed", f"{h['mean_speed_mps']:.2f} m/s"),
                     ("speed vs human (paired)",
                      f"{d['mean']:+.2f} ± {d['se']:.2f} m/s  ({d['faster']}/{d['episodes']} faster)"),
                     ("human min bumper gap", f"{h['min_distance_m']:.2f} m"),
                     ("distance driven (ego / human)", f"{m['distance_m']:.1f} / {h['distance_m']:.1f} m")]
    if "highway_env" in m:  # a stock highway-env environment's own accounting
        h = m["highway_env"]
        rows[2:2] = [("highway-env crashes", f"{h['crashes']}"),
                     ("highway-env return", f"{h['mean_return']:.2f} ± {h['return_std']:.2f}"),
                     ("episode length", f"{h['mean_episode_s']:.1f} ± {h['episode_s_std']:.1f} s")]
    for k, v in rows:
        table.add_row(k, v)
    console = Console()
    console.print(table)
    console.print(f"run directory: {out}")


if __name__ == "__main__":
    sys.exit(main())

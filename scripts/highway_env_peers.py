"""highway-env's own baselines on the episodes our agents drive: the peers of docs/peers.md's highway-env table.

Three peers, each in the **stock** environment (``gymnasium.make(ENV_ID)``, its ``DiscreteMetaAction`` at 1 Hz, its
``Kinematics`` observation, reward, termination), on the episode seeds ``tendency evaluate --seed S --episodes N``
uses (``tendency.episodes.episode_seeds``; episode ``k`` is ``env.reset(seed=k)``, the same traffic our adapter
drives, ``--scenario highway-env:ENV_ID``):

- ``dqn``: SB3 DQN trained as highway-env's ``scripts/sb3_highway_dqn.py`` trains it: ``highway-fast-v0``,
  2·10⁴ steps, ``MlpPolicy`` [256, 256], lr 5e-4, buffer 15 000, learning starts 200, batch 32, γ 0.8,
  target update every 50 steps; driven deterministically, as that script drives it;
- ``ppo``: SB3 PPO as ``scripts/sb3_highway_ppo.py``: ``highway-fast-v0``, 2·10⁴ steps, 6 environments,
  ``n_steps`` = 64·12/6, batch 64, 10 epochs, lr 5e-4, γ 0.8, separate [256, 256] actor and critic; driven as that
  script drives it (``model.predict(obs)``: sampled actions). The script's ``SubprocVecEnv`` becomes a
  ``DummyVecEnv`` (the same 6 environments stepped in one process: the same data on a 2-core machine);
- ``idm``: highway-env's own ``IDMVehicle`` (IDM car following, MOBIL lane changes) in place of the ego, made
  from it at the reset (``IDMVehicle.create_from``: same pose, speed and target speed); the env's actions are
  ignored by it, as by every IDM vehicle.

Trained networks stay in this process; their weights are written as state dicts (``OUT/NAME/weights.pt``, read
with ``torch.load(..., weights_only=True)``) for the record, never as SB3's pickled zip.

Per episode: ``crashed`` (``vehicle.crashed``, highway-env's judgement), ``steps`` (1 Hz policy steps),
``episode_s``, ``return`` (the sum of the env's rewards, the stock scale our adapter reports as ``return``) and
the mean speed (the ego's speed after each policy step). ``OUT/peers.json`` holds them and their means;
``--table`` prints the table of peers and our agents' run directories (``tendency evaluate --scenario
highway-env:ENV_ID``) on the same episodes::

    python scripts/highway_env_peers.py --env highway-v0 --episodes 100 --seed 0 --out runs/hw-peers
    python scripts/highway_env_peers.py --table runs/hw-peers --ours runs/hw-mpc runs/hw-greedy runs/hw-learned
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import gymnasium
import highway_env  # noqa: F401 - registers highway-env's environments
import numpy as np

from tendency.episodes import episode_seeds

TRAIN_ENV = "highway-fast-v0"  # where highway-env's example scripts train both
TRAIN_STEPS = 20_000  # int(2e4) in both scripts
PEERS = ("dqn", "ppo", "idm")


def dqn(seed: int):
    from stable_baselines3 import DQN

    env = gymnasium.make(TRAIN_ENV)
    return DQN("MlpPolicy", env, policy_kwargs=dict(net_arch=[256, 256]), learning_rate=5e-4, buffer_size=15000,
               learning_starts=200, batch_size=32, gamma=0.8, train_freq=1, gradient_steps=1,
               target_update_interval=50, verbose=0, seed=seed)


def ppo(seed: int):
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    n_cpu, batch_size = 6, 64
    env = make_vec_env(TRAIN_ENV, n_envs=n_cpu, vec_env_cls=DummyVecEnv, seed=seed)
    return PPO("MlpPolicy", env, policy_kwargs=dict(net_arch=dict(pi=[256, 256], vf=[256, 256])),
               n_steps=batch_size * 12 // n_cpu, batch_size=batch_size, n_epochs=10, learning_rate=5e-4, gamma=0.8,
               verbose=0, seed=seed)


LEARNERS = {"dqn": dqn, "ppo": ppo}


def trained(peer: str, seed: int, steps: int, weights: pathlib.Path):
    """The peer's network: trained here, or, where an interrupted run left its weights, those weights loaded."""
    import torch

    model = LEARNERS[peer](seed)
    if weights.exists():
        model.policy.load_state_dict(torch.load(weights, weights_only=True))
        return model, False
    model.learn(total_timesteps=steps)
    save_weights(model, weights)
    return model, True


def idm_ego(env) -> None:
    """Replace the env's ego by highway-env's IDM/MOBIL vehicle at the same dynamical state."""
    from highway_env.vehicle.behavior import IDMVehicle

    base = env.unwrapped
    ego = base.vehicle
    idm = IDMVehicle.create_from(ego)
    base.road.vehicles[base.road.vehicles.index(ego)] = idm
    base.controlled_vehicles[0] = idm


def drive(env_id: str, peer: str, model, seeds: list[int]) -> list[dict]:
    """One episode per seed in the stock environment; the per-episode record."""
    env = gymnasium.make(env_id)
    rows = []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            if peer == "idm":
                idm_ego(env)
            env.action_space.seed(seed)
            total, speeds, steps = 0.0, [], 0
            done = truncated = False
            while not (done or truncated):
                if peer == "idm":
                    action = 1  # IDLE; the IDM vehicle ignores it
                else:
                    action, _ = model.predict(obs, deterministic=(peer == "dqn"))
                obs, reward, done, truncated, _ = env.step(action)
                total += float(reward)
                speeds.append(float(env.unwrapped.vehicle.speed))
                steps += 1
            policy_hz = env.unwrapped.config["policy_frequency"]
            rows.append({"seed": int(seed), "crashed": bool(env.unwrapped.vehicle.crashed), "steps": steps,
                         "episode_s": steps / policy_hz, "return": total, "mean_speed_mps": float(np.mean(speeds))})
    finally:
        env.close()
    return rows


def summary(rows: list[dict]) -> dict:
    def mean_se(key):
        x = np.array([r[key] for r in rows], dtype=float)
        return {"mean": float(x.mean()), "se": float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else 0.0}

    return {"episodes": len(rows), "collisions": int(sum(r["crashed"] for r in rows)),
            "collision_rate": float(np.mean([r["crashed"] for r in rows])), "mean_speed_mps": mean_se("mean_speed_mps"),
            "return": mean_se("return"), "episode_s": mean_se("episode_s")}


def save_weights(model, path: pathlib.Path) -> None:
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.policy.state_dict(), path)


def run(args) -> int:
    """Train and drive each peer; ``OUT/peers.json`` grows by a peer as each finishes, so the same command
    continues a stopped run: finished peers are kept, a peer whose weights were written is driven from them."""
    out = pathlib.Path(args.out)
    seeds = episode_seeds(args.seed, args.episodes)
    settings = {"env": args.env, "seed": args.seed, "episode_seeds": seeds, "train_env": TRAIN_ENV,
                "train_steps": args.train_steps}
    report = {**settings, "peers": {}}
    record = out / "peers.json"
    if record.exists():
        earlier = json.loads(record.read_text())
        if {k: earlier.get(k) for k in settings} != settings:
            print(f"highway_env_peers: --out '{out}' holds a run with other settings (--env, --episodes, --seed, "
                  f"--train-steps); choose a new directory", file=sys.stderr)
            return 2
        report["peers"] = earlier["peers"]
    elif out.exists() and any(d.name not in LEARNERS for d in out.iterdir()):  # not a run stopped in its first peer
        print(f"highway_env_peers: --out '{out}' already exists and is not a peers run; choose a new directory",
              file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(1)
    for peer in args.peers:
        if peer in report["peers"]:
            continue
        torch.manual_seed(args.seed)
        started = time.perf_counter()
        model, fresh = (None, False) if peer == "idm" else trained(peer, args.seed, args.train_steps,
                                                                   out / peer / "weights.pt")
        trained_s = time.perf_counter() - started if fresh else None
        torch.manual_seed(args.seed)  # PPO samples its actions: the same draws whether trained here or loaded
        rows = drive(args.env, peer, model, seeds)
        report["peers"][peer] = {**summary(rows), "train_wall_s": trained_s,
                                 "wall_s": time.perf_counter() - started, "per_episode": rows}
        s = report["peers"][peer]
        print(f"{peer}: {s['collisions']} of {s['episodes']} crashed, speed {s['mean_speed_mps']['mean']:.2f} m/s, "
              f"return {s['return']['mean']:.2f}, length {s['episode_s']['mean']:.1f} s", flush=True)
        out.mkdir(parents=True, exist_ok=True)
        partial = record.with_suffix(".json.tmp")
        partial.write_text(json.dumps(report, indent=2))
        partial.replace(record)
        (out / "peers.md").write_text(table(report, []))
    return 0


def ours(run_dir: pathlib.Path) -> dict:
    """Our agent's run directory (``tendency evaluate --scenario highway-env:ENV_ID``) as a table row."""
    m = json.loads((run_dir / "metrics.json").read_text())
    per = m["per_episode"]
    hw = [e["highway_env"] for e in per]
    rows = [{"crashed": bool(e["collided"] or h["crashed"]), "mean_speed_mps": e["mean_speed_mps"],
             "return": h["return"], "episode_s": h["episode_s"]} for e, h in zip(per, hw)]
    name = m["agent"] if not m.get("tendency") else f"{m['agent']} ({m['tendency']})"
    return {"name": name, "seeds": [e["seed"] for e in per], **summary(rows)}


def table(report: dict, our_rows: list[dict]) -> str:
    lines = [f"highway-env `{report['env']}`, {len(report['episode_seeds'])} episodes, seed {report['seed']}", "",
             "| agent | collisions | mean speed [m/s] | return | episode length [s] |", "| --- | --- | --- | --- | --- |"]
    entries = [{"name": f"peer: {k}", **v} for k, v in report["peers"].items()] + our_rows
    for e in entries:
        lines.append(f"| {e['name']} | {e['collisions']} of {e['episodes']} | {e['mean_speed_mps']['mean']:.2f} ± "
                     f"{e['mean_speed_mps']['se']:.2f} | {e['return']['mean']:.2f} ± {e['return']['se']:.2f} | "
                     f"{e['episode_s']['mean']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--env", default="highway-v0", choices=("highway-v0", "highway-fast-v0"))
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--peers", nargs="+", default=list(PEERS), choices=PEERS)
    parser.add_argument("--train-steps", type=int, default=TRAIN_STEPS)
    parser.add_argument("--out")
    parser.add_argument("--table", help="a peers run directory: print its table with --ours run directories")
    parser.add_argument("--ours", nargs="*", default=[])
    args = parser.parse_args(argv)
    if args.table:
        report = json.loads((pathlib.Path(args.table) / "peers.json").read_text())
        rows = [ours(pathlib.Path(d)) for d in args.ours]
        for r in rows:
            if r["seeds"] != report["episode_seeds"]:
                print(f"highway_env_peers: {r['name']} drove other episodes than the peers", file=sys.stderr)
                return 2
        print(table(report, rows), end="")
        return 0
    if not args.out:
        parser.error("--out is required (or --table)")
    if args.episodes < 1 or args.train_steps < 1:
        parser.error("--episodes and --train-steps must be >= 1")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())

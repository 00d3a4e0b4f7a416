"""Convert policy files of the first, pickled format to the current one (maintainers only, trusted files only).

    python scripts/convert_pickled_models.py models/*/policy.zip
    python scripts/convert_pickled_models.py OLD/seed_0/checkpoint.zip --out models/NAME/policy.zip

WARNING: this script UNPICKLES its input (stable-baselines3's ``SAC.load`` of the ``model.zip`` member, whose
``data`` is cloudpickled), which can run any code the file carries. Run it only on files you made yourself or
otherwise trust. ``tendency`` itself never does this: it refuses such files (``tendency.learning.harness.checkpoint``).

Input: a policy export (format ``tendency-sac-policy``, version 1) or a training checkpoint
(``tendency-sac-checkpoint``, version 1; only its policy is kept: the pickled replay buffer, env state and RNG
states are not read, so an old run cannot be resumed). Output: a policy export of the current format
(``meta.json`` with ``converted_from``, ``model.json``, ``weights.pt``), written atomically over the input or
to ``--out``. Before writing, the converted model is loaded the way ``tendency`` loads it and must have
bit-identical tensors and give bit-identical deterministic actions to the old model on ``--observations``
observations drawn uniformly within the observation space; otherwise nothing is written.
"""
from __future__ import annotations

import argparse
import io
import json
import pathlib
import sys
import zipfile

import numpy as np
import torch

from tendency.learning.harness import checkpoint as ckpt
from tendency.learning.harness.sac import describe_sac, load_sac, sac_weights

OLD = {"tendency-sac-policy": 1, "tendency-sac-checkpoint": 1}


def convert(src: pathlib.Path, dst: pathlib.Path, n_obs: int) -> str:
    from stable_baselines3 import SAC

    with zipfile.ZipFile(src) as zf:
        meta = json.loads(zf.read("meta.json"))
        if OLD.get(meta.get("format")) != meta.get("version"):
            raise SystemExit(f"{src}: format {meta.get('format')!r} version {meta.get('version')!r} is not an old "
                             f"pickled policy export or checkpoint")
        old = SAC.load(io.BytesIO(zf.read("model.zip")), device="cpu")  # unpickles: trusted input only
    saved = ckpt.SavedModel(describe_sac(old), sac_weights(old))
    new = load_sac(saved.description, saved.weights, where=str(src))
    a, b = old.policy.state_dict(), new.policy.state_dict()
    if a.keys() != b.keys() or not all(torch.equal(a[k], b[k]) for k in a):
        raise SystemExit(f"{src}: converted weights differ; nothing written")
    space = old.observation_space
    low, high = np.maximum(space.low, -10.0), np.minimum(space.high, 10.0)
    obs = np.random.default_rng(0).uniform(low, high, size=(n_obs, *space.shape)).astype(space.dtype)
    act_old, act_new = old.predict(obs, deterministic=True)[0], new.predict(obs, deterministic=True)[0]
    if not np.array_equal(act_old, act_new):
        raise SystemExit(f"{src}: converted model acts differently (max |diff| "
                         f"{np.max(np.abs(act_old - act_new)):.3g}); nothing written")
    converted_from = {"format": meta["format"], "version": meta["version"]}
    meta = {k: v for k, v in meta.items() if k not in ("format", "version")}
    meta["converted_from"] = converted_from
    ckpt.write_policy(dst, meta=meta, model=saved)
    ckpt.read_model(dst)  # the written file passes the loader's checks
    return f"{src} -> {dst}: tensors identical, {n_obs} deterministic actions identical"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", type=pathlib.Path, nargs="+", help="old policy.zip / checkpoint.zip files")
    ap.add_argument("--out", type=pathlib.Path, help="output file (one input only); default: over the input")
    ap.add_argument("--observations", type=int, default=500, help="observations the actions are compared on")
    args = ap.parse_args(argv)
    if args.out is not None and len(args.files) != 1:
        ap.error("--out takes one input file")
    for src in args.files:
        dst = args.out or src
        if dst == src and json.loads(zipfile.ZipFile(src).read("meta.json")).get("format") != "tendency-sac-policy":
            ap.error(f"{src}: a training checkpoint converts to a policy export; give --out")
        print(convert(src, dst, args.observations))
    return 0


if __name__ == "__main__":
    sys.exit(main())

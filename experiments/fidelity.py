"""How far physim drifts from pybox2d on random scenes: the error distribution.

    python -m experiments.fidelity [--scenes 1000] [--seed 0] [--kind random|spread]

For each 40-frame scene (``physim.scenes``), the largest distance between a puck in physim
and the same puck in pybox2d over all frames; prints one JSON line with its quantiles and the
fractions of scenes within 1e-4 m and 1 cm.
"""

from __future__ import annotations

import argparse
import json

import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

import physim
from physim.physics.box2d_reference import box2d_rollout
from physim.scenes import random_scenes, spread_scenes


SCENE_CHUNK = 16
"""Scenes per physics call of :func:`scene_errors`: any number of scenes runs one compiled
program (the last chunk is padded with its first scene), so the fidelity tests' scene sets of
1 to 160 share one compile."""


def _rollout_chunks(cfg, sc):
    """physim's positions [N, T, 4, 2] of the scenes, SCENE_CHUNK worlds per call."""
    out = []
    for lo in range(0, sc.n, SCENE_CHUNK):
        idx = np.arange(lo, lo + SCENE_CHUNK)
        idx = np.where(idx < sc.n, idx, lo)  # padding repeats the chunk's first scene
        s = physim.PuckState(pos=jnp.asarray(sc.pos[idx], jnp.float32),
                             vel=jnp.asarray(sc.vel[idx], jnp.float32))
        traj = physim.rollout(cfg, s, np.asarray(sc.masses[idx], np.float32),
                              np.asarray(sc.forces[idx], np.float32),
                              np.asarray(sc.obj[idx], np.int32),
                              np.asarray(sc.path[idx], np.float32))
        out.append(np.swapaxes(np.asarray(traj.pos), 0, 1)[:min(SCENE_CHUNK, sc.n - lo)])
    return np.concatenate(out, 0)


def scene_errors(cfg, sc, progress=False):
    """Per scene and frame the largest puck position error (metres) against pybox2d, [N, T],
    and pybox2d's positions [N, T, 4, 2]."""
    traj = _rollout_chunks(cfg, sc)
    ref = np.stack([box2d_rollout(cfg, sc.pos[k], sc.vel[k], sc.masses[k], sc.forces[k],
                                  sc.obj[k], sc.path[k])[0]
                    for k in tqdm(range(sc.n), disable=not progress, desc="pybox2d")])
    errs = np.linalg.norm(traj - ref, axis=-1).max(-1)
    return errs, ref


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kind", choices=("random", "spread"), default="random")
    args = ap.parse_args(argv)
    if args.scenes < 1:
        ap.error("--scenes must be >= 1")
    make = random_scenes if args.kind == "random" else spread_scenes
    errs, _ = scene_errors(physim.WorldConfig(), make(args.seed, args.scenes), progress=True)
    worst = errs.max(1)
    q = [0.5, 0.75, 0.9, 0.95, 0.99, 1.0]
    print(json.dumps({
        "kind": args.kind, "scenes": args.scenes, "seed": args.seed,
        "max_error_m_quantiles": {str(k): float(f"{v:.3g}") for k, v in
                                  zip(q, np.quantile(worst, q))},
        "within_1e-4_m": float((worst < 1e-4).mean()),
        "within_1_cm": float((worst < 0.01).mean()),
    }))


if __name__ == "__main__":
    main()

"""Measure predictor architectures on real dynamics: the numbers behind the curiosity agents'
predictor (docs/curiosity.md, "The predictor").

    python -m experiments.curiosity_predictor --out FILE.json [--train 96] [--test 32]
        [--actions 6] [--steps 400] [--seed 0]

Episodes of random puck-holding actions from the reference training conditions, simulated by
physim's engine (:func:`agents.curiosity.episodes.random_episodes`), the first ``--train``
to fit on, the next ``--test`` held out. Each variant (:data:`VARIANTS`) is trained for
``--steps`` Adam steps on batches of 16 episodes of :func:`agents.curiosity.predictor.
sequential_loss`; on the held-out episodes it reports that loss (each action predicted from
the episode's earlier ones), the same with the latent left at 0 (what inferring the episode
adds), the loss of coasting (the untrained predictor), and the learning progress of an
action that reveals nothing (pucks at rest far apart, nothing held) as a share of the mean
of the held-out episodes' real actions. Writes one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from agents.curiosity import predictor as P
from agents.curiosity import rewards as R
from agents.curiosity.config import CuriosityConfig
from agents.curiosity.episodes import random_episodes
from agents.curiosity.windows import Windows, add_action, empty_episode
from experiments import runs

VARIANTS = {
    "gated, 32 wide, noise 0.25": dict(noise_var=0.25),
    "ungated, noise 0.25": dict(gate=False, noise_var=0.25),
    "gated, 64 wide, noise 0.25": dict(hidden=64, noise_var=0.25),
    "gated, 4 + 4 latents, noise 0.25": dict(mass_latent=4, force_latent=4, noise_var=0.25),
    "gated, noise 1": dict(noise_var=1.0),
    "gated, noise 4": dict(noise_var=4.0),
    "ungated, noise 4": dict(gate=False, noise_var=4.0),
}


def still_windows(n_windows: int) -> Windows:
    """Windows in which nothing can happen: pucks at rest in the corners, nothing held."""
    rest = jnp.asarray([[0.5, 0.5, 0.0, 0.0], [5.5, 0.5, 0.0, 0.0], [0.5, 3.5, 0.0, 0.0],
                        [5.5, 3.5, 0.0, 0.0]], jnp.float32)
    b = lambda a, s: jnp.broadcast_to(a, (n_windows,) + s)  # noqa: E731
    return Windows(start=b(rest, (4, 4)), end=b(rest, (4, 4)),
                   cursor=b(jnp.asarray([3.0, 2.0]), (3, 2)),
                   held=jnp.zeros((n_windows,), jnp.int32))


def null_share(cfg, params, held: Windows, episodes: int = 8) -> float:
    """|LP of a still action after three real ones| / mean LP of those real ones, over the
    first ``episodes`` held-out episodes."""
    ratios = []
    for e in range(episodes):
        ep = empty_episode(4, cfg.n_windows)
        lps = []
        for k in range(3):
            new = jax.tree.map(lambda a: a[e, k], held)
            lps.append(float(R.step_rewards(cfg, params, ep, new)["learning_progress"]))
            ep = add_action(ep, new)
        null = float(R.step_rewards(cfg, params, ep, still_windows(cfg.n_windows))[
            "learning_progress"])
        ratios.append(abs(null) / max(np.mean(lps), 1e-9))
    return float(np.mean(ratios))


def measure(cfg, train_w, test_w, steps: int, seed: int) -> dict:
    net = P.net_of(cfg)
    valid = lambda w: jnp.ones(w.held.shape[:2], bool)  # noqa: E731
    loss = jax.jit(lambda p, w: P.sequential_loss(cfg, net, p, w, valid(w)))
    no_latent = jax.jit(lambda p, w: P.sequential_loss(
        dataclasses.replace(cfg, prior_precision=1e9), net, p, w, valid(w)))
    ts = P.create_predictor(cfg, jax.random.PRNGKey(seed))
    coasting = float(loss(ts.params, test_w))
    step = jax.jit(lambda ts, w: P.predictor_update(cfg, ts, w, valid(w)))
    rng = np.random.default_rng(seed)
    n = train_w.held.shape[0]
    t0 = time.perf_counter()
    for _ in range(steps):
        idx = rng.integers(0, n, 16)
        ts, _ = step(ts, jax.tree.map(lambda a: a[idx], train_w))
    jax.block_until_ready(ts.params)
    return dict(test_loss=float(loss(ts.params, test_w)),
                test_loss_latent_at_0=float(no_latent(ts.params, test_w)),
                coasting_loss=coasting, null_progress_share=null_share(cfg, ts.params, test_w),
                train_s=round(time.perf_counter() - t0, 1),
                parameters=int(sum(x.size for x in jax.tree.leaves(ts.params))))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.curiosity_predictor",
                                 description="Measure predictor architectures.")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--train", type=int, default=96)
    ap.add_argument("--test", type=int, default=32)
    ap.add_argument("--actions", type=int, default=6)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", nargs="+", choices=list(VARIANTS),
                    help="measure only these (default: all)")
    args = ap.parse_args(argv)
    runs.check_writable(ap, args.out.parent)
    for name in ("train", "test", "actions", "steps"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1")
    base = CuriosityConfig()
    w, _ = random_episodes(base, args.train + args.test, args.actions, args.seed)
    train_w = jax.tree.map(lambda a: a[:args.train], w)
    test_w = jax.tree.map(lambda a: a[args.train:], w)
    out = dict(command="python -m experiments.curiosity_predictor " + " ".join(
        sys.argv[1:] if argv is None else argv), variants={})
    ap_names = args.variants or list(VARIANTS)
    for name in ap_names:
        over = VARIANTS[name]
        cfg = dataclasses.replace(base, **over)
        out["variants"][name] = dict(settings=over, **measure(cfg, train_w, test_w, args.steps,
                                                              args.seed))
        print(json.dumps({name: out["variants"][name]}), flush=True)
    runs.atomic_write_text(args.out, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

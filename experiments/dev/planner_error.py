"""The EIG planner's approximation (top-K truths, C candidate actions) against the exact
planner (K = H, all 645 actions), on a small space: error, regret and optimism per (K, C).

    python -m experiments.dev.planner_error [--hypotheses small:8x8] [--task mass] [--frames 40]

Prints one JSON line of settings, then one per (truth mode, K, C).
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np

from agents.dqn.config import make_config, make_env
from agents.planning import planner as P
from physim import observer as O
from physim.actions import N_ACTIONS


def measure_error(hypotheses: str = "small:8x8", task: str = "mass", n_frames: int = 40,
                  conditions=(0, 1, 2), warmup_actions=(0, 2), ks=(1, 2, 4, 8, 16),
                  cs=(8, 16, 32, 645), draws: int = 50, seed: int = 0) -> dict:
    """Top-K and candidate-subset error against K = H and all 645 actions, on a small space.

    For each test condition and each number of random warm-up actions, the exact gain of all
    645 actions under every truth (pair gains [645, H]) is computed once; any (K, C, truths)
    planner is then emulated from them on the host (its truths and weights, its C random
    candidates), ``draws`` times. Reports per (mode, K, C), averaged over states and draws:
    ``abs_err`` (mean |G_K(a) - G(a)| over all actions, C-independent), ``regret``
    (G(a*) - G(chosen), bits; a* the exact best of all 645), ``optimism`` (predicted minus
    exact gain of the chosen action), and the exact best gain ``best`` for scale.
    """
    env = make_env(make_config("paper", task=task, hypotheses=hypotheses, n_frames=n_frames),
                   "test")
    space = O.space_arrays(env.space)
    h = space.size
    exact = P.PlannerConfig(top_k=h, n_candidates=N_ACTIONS, chunk=129)
    score = jax.jit(lambda b, w, c: P.expected_gains(
        exact, env.cfg_world, env.cfg_obs, space, env.target, b, w, c,
        jnp.arange(N_ACTIONS, dtype=jnp.int32), jax.random.PRNGKey(0)))
    step = jax.jit(env.step)
    rng = np.random.default_rng(seed)
    states = []
    for c in conditions:
        for n_warm in warmup_actions:
            st = env.reset_to(int(c))
            for _ in range(n_warm):
                st = step(st, jnp.int32(rng.integers(N_ACTIONS)))
            ep = st.pipeline_state
            out = score(ep.belief, ep.world, ep.cursor)
            order = np.argsort(np.asarray(out["truths"]))  # pair columns -> hypothesis order
            states.append((np.asarray(ep.belief.log_posterior, np.float64),
                           np.asarray(out["pair_gain"], np.float64)[:, order]))
    rows = []
    for mode in P.TRUTH_MODES:
        for k in ks:
            if k > h:
                continue
            for c in cs:
                err, reg, opt, best = [], [], [], []
                for lp, pair in states:
                    p = np.exp(lp - lp.max())
                    p /= p.sum()
                    g_exact = pair @ p
                    for _ in range(draws):
                        if mode == "top":
                            idx = np.argsort(-(lp + rng.uniform(0, 1e-4, h)))[:k]
                            w = p[idx] / p[idx].sum()
                        else:
                            idx = rng.choice(h, k, p=p)
                            w = np.full(k, 1.0 / k)
                        g_k = pair[:, idx] @ w
                        cand = (np.arange(N_ACTIONS) if c == N_ACTIONS
                                else rng.choice(N_ACTIONS, c, replace=False))
                        a = cand[np.argmax(g_k[cand])]
                        err.append(np.mean(np.abs(g_k - g_exact)))
                        reg.append(g_exact.max() - g_exact[a])
                        opt.append(g_k[a] - g_exact[a])
                        best.append(g_exact.max())
                rows.append(dict(truths=mode, top_k=k, n_candidates=c,
                                 abs_err=float(np.mean(err)), regret=float(np.mean(reg)),
                                 optimism=float(np.mean(opt)), best=float(np.mean(best))))
    min_gain = float(min((pair @ (np.exp(lp) / np.exp(lp).sum())).min() for lp, pair in states))
    return dict(hypotheses=hypotheses, task=task, n_frames=n_frames, n_states=len(states),
                min_exact_gain=min_gain, rows=rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.dev.planner_error")
    ap.add_argument("--hypotheses", default="small:8x8")
    ap.add_argument("--task", default="mass", choices=O.TARGETS)
    ap.add_argument("--frames", type=int, default=40)
    args = ap.parse_args(argv)
    res = measure_error(hypotheses=args.hypotheses, task=args.task, n_frames=args.frames)
    print(json.dumps({k: v for k, v in res.items() if k != "rows"}))
    for r in res["rows"]:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

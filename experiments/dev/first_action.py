"""How a trained value agent ranks the first action, against the planner's expected gain.

``python -m experiments.dev.first_action --run DIR [DIR ...] [--split test] [--actions 48]
[--truths 16] [--seed 0] [--out FILE]``

For each condition of the split, at the episode's first decision (the state after the
passive window, where every game of a condition starts from the same belief), it scores
``--actions`` actions drawn at random, plus each run's greedy choice, with the planner's
expected target gain (:func:`agents.planning.planner.expected_gains`, ``--truths`` K truths drawn from
the belief, the same truths for every action), and reports per condition and pooled:

* ``spearman``: the rank correlation of the run's Q-values with those gains over the random
  actions (1: it orders them as the planner would);
* ``gain_pick``: the gain of the run's greedy choice; ``gain_best16``: the mean over
  conditions of the best of 16 of the random actions (what the planner's default candidate
  set finds, up to its own estimate's noise); ``gain_mean``: the random actions' mean;
* ``q_pick`` minus the gain: how much the run over-predicts its own choice.

Why: on the force task the belief agent's first action finds 0.45-0.56 bits against the
planner's 0.78 (docs/agents.md), so the gap starts there; this separates a network that
cannot order the actions from one whose argmax picks its own errors.
The rows are printed as JSON lines and written to ``--out`` (atomically) if given.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from agents.planning import planner
from agents.dqn.config import make_env
from experiments import runs
from experiments.evaluate import load_train_state
from physim import observer as O
from physim.actions import N_ACTIONS
from physim.conditions import SPLITS


def _scores(cfg, policies, split: str, n_actions: int, n_truths: int, seed: int) -> list[dict]:
    env = make_env(cfg, split)
    space = O.space_arrays(env.space)
    pcfg = planner.PlannerConfig(top_k=n_truths, n_candidates=min(n_actions, N_ACTIONS),
                                 truths="sample")
    pcfg.check_space(space.size)
    gains = jax.jit(lambda ep, acts, k: planner.expected_gains(
        pcfg, env.cfg_world, env.cfg_obs, space, env.target, ep.belief, ep.world, ep.cursor,
        acts, k)["gain"])
    rows = []
    key = jax.random.PRNGKey(seed)
    for c in range(env.n_conditions):
        key, k_act, k_truth = jax.random.split(key, 3)
        state = env.reset_to(c)
        rand = np.asarray(jax.random.choice(k_act, N_ACTIONS, (n_actions,), replace=False))
        q_all = [np.asarray(apply_fn(params, state.obs)) for apply_fn, params in policies]
        picks = [int(np.argmax(q)) for q in q_all]
        acts = np.concatenate([rand, np.asarray(picks)]).astype(np.int32)
        g = np.asarray(gains(state.pipeline_state, jnp.asarray(acts), k_truth))
        g_rand, g_pick = g[:n_actions], g[n_actions:]
        best16 = float(np.max(g_rand[:16]))
        for r, (q, a) in enumerate(zip(q_all, picks)):
            rows.append(dict(condition=c, run=r, pick=a, gain_pick=float(g_pick[r]),
                             q_pick=float(q[a]), gain_best16=best16,
                             gain_mean=float(np.mean(g_rand)),
                             gain_max=float(np.max(g_rand)),
                             spearman=float(stats.spearmanr(q[rand], g_rand).statistic)))
    return rows


def summary(rows: list[dict]) -> dict:
    """Pooled means over conditions and runs."""
    keys = ("spearman", "gain_pick", "q_pick", "gain_best16", "gain_mean", "gain_max")
    out = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    out["over_prediction"] = out["q_pick"] - out["gain_pick"]
    out["pick_beats_best16"] = float(np.mean([r["gain_pick"] >= r["gain_best16"] for r in rows]))
    out["rows"] = len(rows)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.dev.first_action",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, nargs="+", required=True,
                    help="trained value-agent run folders (same task and settings)")
    ap.add_argument("--split", default="test", choices=SPLITS)
    ap.add_argument("--actions", type=int, default=48, help="random actions scored (>= 16)")
    ap.add_argument("--truths", type=int, default=16, help="truths drawn per condition")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="JSONL file for the rows + summary")
    args = ap.parse_args(argv)
    if not 16 <= args.actions <= N_ACTIONS:
        ap.error(f"--actions must be in [16, {N_ACTIONS}], got {args.actions}")
    if args.truths < 1:
        ap.error(f"--truths must be >= 1, got {args.truths}")
    for d in args.run:
        if not (d / "config.json").is_file():
            ap.error(f"{d} is not a training run (no config.json)")
    loaded = [load_train_state(d) for d in args.run]
    cfg = loaded[0][0]
    if any((c.task, c.hypotheses, c.n_frames) != (cfg.task, cfg.hypotheses, cfg.n_frames)
           for c, _ in loaded):
        ap.error("the runs must share task, hypotheses and frames")
    policies = [(ts.apply_fn, ts.params) for _, ts in loaded]
    rows = _scores(cfg, policies, args.split, args.actions, args.truths, args.seed)
    summ = dict(summary(rows), task=cfg.task, split=args.split, runs=[str(d) for d in args.run],
                actions=args.actions, truths=args.truths, seed=args.seed)
    text = "".join(json.dumps(r) + "\n" for r in rows + [summ])
    if args.out is not None:
        runs.atomic_write_text(args.out, text)
    sys.stdout.write(json.dumps(summ) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

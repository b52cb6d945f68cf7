"""Wall time per decision: a trained policy's forward pass against the EIG planner's scoring.

    python -m experiments.decision_cost --task T [--run DIR] [--top-k K] [--candidates C]
        [--search N [--search-hypotheses M]] [--repeats N] [--out FILE]

Both are timed on the same machine, in one process, on the state of test game 0 after its
passive window: the policy alone (``act`` of :func:`agents.evaluation.greedy_policy`, one
game, jitted: the network's forward pass and the argmax) and the planner's scoring alone
(:func:`agents.planning.planner.plan` for one game at K truths and C candidates, jitted: C x K x
(H + 1) simulated worlds). With ``--search N`` the network's search policy
(:func:`agents.planning.search.search_policy`: its N best actions simulated over M hypotheses, N x (M +
1) worlds) is timed the same way, network included (``search_s``). Each is compiled and run once first, then timed ``repeats`` times
(medians are reported; these machines are noisy). Without ``--run`` the belief network is
timed at fresh parameters (its cost does not depend on their values). Prints one JSON line
and, with ``--out``, writes it atomically.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from agents.dqn import learner
from agents import evaluation
from agents.planning import planner, search
from agents.dqn.config import TrainConfig, default_preset, make_config, make_env
from experiments import runs
from physim import observer as O
from physim.observer import TARGETS


def median_seconds(fn, repeats: int) -> float:
    """The median wall time of ``repeats`` calls of ``fn`` (blocked until ready), after one
    call that compiles and runs it."""
    jax.block_until_ready(fn())  # compile and run once
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def measure(cfg: TrainConfig, policy, top_k: int, n_candidates: int, repeats: int = 20,
            planner_repeats: int = 5, search_policy=None) -> dict:
    """Seconds per decision (medians) of ``policy`` and of the planner on ``cfg``'s test env,
    and of ``search_policy`` (an evaluation Policy) if given."""
    env = make_env(cfg, "test")
    state = jax.tree_util.tree_map(lambda a: a[None], env.reset_to(0))  # one game, [1, ...]
    key = jax.random.PRNGKey(0)
    act = jax.jit(policy.act)
    policy_s = median_seconds(lambda: act(policy.params, key, state), repeats)
    pcfg = planner.PlannerConfig(top_k=top_k, n_candidates=n_candidates)
    space = O.space_arrays(env.space)
    ep = env.reset_to(0).pipeline_state
    score = jax.jit(lambda k: planner.plan(pcfg, env.cfg_world, env.cfg_obs, space,
                                           env.target, ep.belief, ep.world, ep.cursor,
                                           k)["action"])
    planner_s = median_seconds(lambda: score(key), planner_repeats)
    out = dict(task=cfg.task, model=cfg.model, policy_s=policy_s, planner_s=planner_s,
               planner_top_k=top_k, planner_candidates=n_candidates,
               ratio=planner_s / policy_s, repeats=repeats, planner_repeats=planner_repeats,
               devices=jax.device_count(), platform=jax.default_backend())
    if search_policy is not None:
        sact = jax.jit(search_policy.act)
        out["search_s"] = median_seconds(lambda: sact(search_policy.params, key, state), repeats)
        out["search_ratio"] = planner_s / out["search_s"]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.decision_cost",
                                 description="Time a policy's decision against the planner's.")
    ap.add_argument("--task", choices=TARGETS, required=True)
    ap.add_argument("--run", type=Path, help="a trained run (default: a fresh belief network)")
    ap.add_argument("--top-k", type=int, default=planner.PlannerConfig.top_k)
    ap.add_argument("--candidates", type=int, default=planner.PlannerConfig.n_candidates)
    ap.add_argument("--search", type=int, metavar="N",
                    help="also time the network's search policy with N proposals")
    ap.add_argument("--search-hypotheses", type=int, metavar="M",
                    default=search.SearchConfig.hypotheses)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--hypotheses", default="reference")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--out", type=Path, help="write the JSON line to this file too")
    args = ap.parse_args(argv)
    if args.out is not None:
        runs.check_writable(ap, args.out.parent)
    if args.repeats < 1 or args.top_k < 1 or args.candidates < 1:
        ap.error("--repeats, --top-k and --candidates must be >= 1")
    if args.search is not None:
        try:
            search.SearchConfig(proposals=args.search, hypotheses=args.search_hypotheses)
        except ValueError as e:
            ap.error(f"--search: {e}")
    if args.run is not None:
        from experiments.evaluate import load_train_state
        if not (args.run / "config.json").exists():
            ap.error(f"--run: no run in {args.run} (config.json missing)")
        try:
            cfg, ts = load_train_state(args.run)
        except (FileNotFoundError, ValueError) as e:
            ap.error(f"--run: {e}")
        if cfg.task != args.task:
            ap.error(f"--run {args.run} trained on {cfg.task}, not {args.task}")
    else:
        try:
            cfg = make_config(default_preset("belief"), task=args.task,
                              hypotheses=args.hypotheses, n_frames=args.frames)
        except ValueError as e:
            ap.error(str(e))
        ts = learner.create_train_state(cfg, jax.random.PRNGKey(0),
                                    make_env(cfg, "test").observation_size)
    policy = evaluation.greedy_policy(ts.apply_fn, ts.params)
    try:
        searcher = None if args.search is None else search.search_policy(
            make_env(cfg, "test"), ts.apply_fn, ts.params, proposals=args.search,
            hypotheses=args.search_hypotheses)
        out = measure(cfg, policy, args.top_k, args.candidates, args.repeats,
                      search_policy=searcher)
    except ValueError as e:
        ap.error(str(e))
    line = json.dumps(out)
    if args.out is not None:
        runs.atomic_write_text(args.out, line + "\n")
    print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())

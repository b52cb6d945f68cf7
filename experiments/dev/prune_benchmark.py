"""The observer's pruning, paired A/B in one process: ObserverConfig(prune=True) against
prune=False (the full computation), on the same games and the same machine.

Modes (``--what``), each printing one JSON line:

* ``train``: environment steps per second of a training run (``--preset``, default ``fast``:
  8 parallel episodes). Both runs start from the same key; after one warm-up chunk each
  (compile), ``--rounds`` chunks of each are timed alternately. Reports the medians and
  their ratio (pruned / full).
* ``games``: play the split's games (``--split``, default test: 20 games) with ``--policy``
  (``random``, ``eig``: the planner of agents/planning/planner.py, or ``run`` with ``--run DIR``: a
  trained network) under both settings. Reports the wall time of each (compile excluded:
  each is played once to compile, then timed; ``--repeat`` times alternately) and the
  exactness numbers: games whose actions differ, the largest difference of a per-action
  reward (target and mismatched, bits) and the largest total variation between the pruned
  and full marginals (mass and force) after any action.
* ``alive``: how many hypotheses each margin would keep, under random play on the split.

Examples (reference space, 2-core CPU; the numbers are in docs/observer.md):

    python -m experiments.dev.prune_benchmark --what train --task mass --rounds 5
    python -m experiments.dev.prune_benchmark --what games --policy random --task mass
    python -m experiments.dev.prune_benchmark --what games --policy eig --task mass
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np


def _env_pair(env):
    """(pruned, full): ``env`` (whatever its ObserverConfig says about pruning) rebuilt with
    prune=True and prune=False, everything else equal."""
    from physim.env import PhysimEnv

    out = []
    for prune in (True, False):
        cfg_obs = dataclasses.replace(env.cfg_obs, prune=prune)
        kw = {}
        if hasattr(env, "observation"):
            kw["observation"] = env.observation
        out.append(PhysimEnv(env.target, split="train", cfg_world=env.cfg_world,
                             cfg_obs=cfg_obs, space=env.space, conditions=env.conditions,
                             **kw))
    return tuple(out)


def bench_train(args) -> dict:
    from agents.dqn import training
    from agents.dqn.config import make_config, make_env

    overrides = dict(task=args.task, hypotheses=args.hypotheses)
    if args.chunk_episodes:
        overrides["chunk_episodes"] = args.chunk_episodes
    cfg = make_config(args.preset, **overrides)
    envs = dict(zip(("pruned", "full"), _env_pair(make_env(cfg, "train"))))
    key = jax.random.PRNGKey(args.seed)
    fns = {k: training.make_chunk_fn(cfg, e) for k, e in envs.items()}
    carries = {k: training.init_carry(cfg, e, key) for k, e in envs.items()}
    compile_s, rates = {}, {k: [] for k in envs}
    for k in envs:  # warm-up chunk: compiles
        t0 = time.perf_counter()
        carries[k], _ = fns[k](carries[k], carries[k].n_completed + cfg.chunk_episodes)
        jax.block_until_ready(carries[k])
        compile_s[k] = time.perf_counter() - t0
    for _ in range(args.rounds):
        for k in envs:
            steps0 = int(carries[k].n_steps)
            t0 = time.perf_counter()
            carries[k], _ = fns[k](carries[k], carries[k].n_completed + cfg.chunk_episodes)
            jax.block_until_ready(carries[k])
            dt = time.perf_counter() - t0
            rates[k].append((int(carries[k].n_steps) - steps0) * cfg.n_envs / dt)
    med = {k: float(np.median(v)) for k, v in rates.items()}
    return dict(what="train", preset=args.preset, task=args.task, hypotheses=args.hypotheses,
                n_envs=cfg.n_envs, chunk_episodes=cfg.chunk_episodes, rounds=args.rounds,
                env_steps_per_s_pruned=med["pruned"], env_steps_per_s_full=med["full"],
                ratio=med["pruned"] / med["full"],
                ratios_per_round=[p / f for p, f in zip(rates["pruned"], rates["full"])],
                first_chunk_s=compile_s)


def _policy(args, env, trained):
    from agents import evaluation

    if args.policy == "random":
        return evaluation.random_policy()
    if args.policy == "eig":
        from agents.planning.planner import eig_policy
        return eig_policy(env)
    return trained


def _trace(env, games, conditions):
    """Rewards [N, 24] x 2 and the marginals after every action, replayed from the games'
    actions on ``env`` (the same observer the games were played with)."""
    from physim import observer as O

    step = jax.jit(jax.vmap(env.step))
    state = jax.vmap(env.reset_to)(jnp.asarray(conditions, jnp.int32))
    arrays = O.space_arrays(env.space)
    marg = []
    for t in range(games["actions"].shape[1]):
        state = step(state, jnp.asarray(games["actions"][:, t], jnp.int32))
        lm, lf = O.marginals(state.pipeline_state.belief.log_posterior, arrays.n_masses,
                             arrays.n_forces)
        marg.append((np.exp(np.asarray(lm, np.float64)), np.exp(np.asarray(lf, np.float64))))
    return marg


def bench_games(args) -> dict:
    from agents import evaluation
    from agents.dqn.config import make_config, make_env

    trained = None
    if args.policy == "run":  # a trained network, on the environment of its run
        from pathlib import Path

        from experiments.evaluate import load_policy
        cfg, trained = load_policy(Path(args.run))
        args.task, args.hypotheses = cfg.task, cfg.hypotheses
    else:
        cfg = make_config("paper", task=args.task, hypotheses=args.hypotheses)
    envs = dict(zip(("pruned", "full"), _env_pair(make_env(cfg, args.split))))
    conditions = np.arange(envs["pruned"].n_conditions if args.games <= 0
                           else min(args.games, envs["pruned"].n_conditions))
    key = jax.random.PRNGKey(args.seed)
    games, times, first = {}, {k: [] for k in envs}, {}
    for k, env in envs.items():  # compile (and the first play)
        t0 = time.perf_counter()
        games[k] = evaluation.play(env, _policy(args, env, trained), key, conditions)
        first[k] = time.perf_counter() - t0
    for _ in range(args.repeat):
        for k, env in envs.items():
            t0 = time.perf_counter()
            again = evaluation.play(env, _policy(args, env, trained), key, conditions)
            times[k].append(time.perf_counter() - t0)
            assert np.array_equal(again["actions"], games[k]["actions"])
    p, f = games["pruned"], games["full"]
    same = np.all(p["actions"] == f["actions"], axis=1)
    live = np.arange(p["actions"].shape[1])[None, :] < np.minimum(p["done_step"],
                                                                  f["done_step"])[:, None]
    d_target = np.abs(p["target_bits"] - f["target_bits"])[live]
    d_mis = np.abs(p["mismatched_bits"] - f["mismatched_bits"])[live]
    # marginals: replay the pruned games' actions under both observers
    tv = 0.0
    mp, mf = _trace(envs["pruned"], p, conditions), _trace(envs["full"], p, conditions)
    for t, ((pm, pf), (fm, ff)) in enumerate(zip(mp, mf)):
        rows = t < p["done_step"]
        if rows.any():
            tv = max(tv, float(0.5 * np.abs(pm - fm).sum(-1)[rows].max()),
                     float(0.5 * np.abs(pf - ff).sum(-1)[rows].max()))
    out = dict(what="games", policy=args.policy, task=args.task, split=args.split,
               hypotheses=args.hypotheses, n_games=int(len(conditions)),
               games_with_other_actions=int((~same).sum()),
               first_differing_games=[int(i) for i in np.flatnonzero(~same)[:5]],
               max_reward_diff_bits=float(max(d_target.max(initial=0), d_mis.max(initial=0))),
               max_marginal_tv=tv,
               mean_actions_pruned=float(p["done_step"].mean()),
               mean_actions_full=float(f["done_step"].mean()),
               first_play_s={k: round(v, 2) for k, v in first.items()})
    if args.repeat:
        med = {k: float(np.median(v)) for k, v in times.items()}
        out.update(play_s_pruned=med["pruned"], play_s_full=med["full"],
                   speedup=med["full"] / med["pruned"])
    return out


def alive_counts(args) -> dict:
    """Mean alive hypotheses before each of the first 10 actions (games still playing) at
    margins 20, 24, 25 and 30 nats, under the full observer and ``--policy random``."""
    from agents import evaluation
    from agents.dqn.config import make_config, make_env

    cfg = make_config("paper", task=args.task, hypotheses=args.hypotheses)
    env = _env_pair(make_env(cfg, args.split))[1]
    conditions = np.arange(env.n_conditions)
    games = evaluation.play(env, evaluation.random_policy(), jax.random.PRNGKey(args.seed),
                            conditions)
    step = jax.jit(jax.vmap(env.step))
    state = jax.vmap(env.reset_to)(jnp.asarray(conditions, jnp.int32))
    margins = (20.0, 24.0, 25.0, 30.0)
    rows = {m: [] for m in margins}
    for t in range(10):
        lp = np.asarray(state.pipeline_state.belief.log_posterior)
        live = t < games["done_step"]
        for m in margins:
            n = (lp >= lp.max(-1, keepdims=True) - np.float32(m)).sum(-1)
            rows[m].append(round(float(n[live].mean()), 1) if live.any() else None)
        state = step(state, jnp.asarray(games["actions"][:, t], jnp.int32))
    h = lp.shape[-1]
    return dict(what="alive", task=args.task, split=args.split, n_games=int(len(conditions)),
                alive_before_action={str(m): v for m, v in rows.items()},
                share_of_first_8={str(m): round(sum(v[:8]) / (8 * h), 3)
                                  for m, v in rows.items()})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--what", choices=("train", "games", "alive"), default="train")
    ap.add_argument("--task", choices=("mass", "force"), default="mass")
    ap.add_argument("--hypotheses", default="reference")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--chunk-episodes", type=int, default=0)
    ap.add_argument("--policy", choices=("random", "eig", "run"), default="random")
    ap.add_argument("--run", default=None)
    ap.add_argument("--split", default="test")
    ap.add_argument("--games", type=int, default=0, help="first N conditions (0: all)")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)
    res = dict(train=bench_train, games=bench_games, alive=alive_counts)[args.what](args)
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()

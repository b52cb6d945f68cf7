"""Evaluate a policy on every condition of a split: one game per condition.

    python -m experiments.evaluate --run DIR [DIR ...] --split {train,test} [--out OUT]
    python -m experiments.evaluate --model random --task T --seed S [--split test] --out OUT
    python -m experiments.evaluate --model eig --task T --seed S [--top-k K] [--candidates C]
        [--truths {top,sample}] [--split test] --out OUT
    python -m experiments.evaluate --model random_mouse --task T --seed S [--split test] --out OUT
    python -m experiments.evaluate --model scripted_mouse --task T [--near M] [--past M] [--aim A] --out OUT
    python -m experiments.evaluate --run DIR [DIR ...] --search N [--search-hypotheses M]
        [--split test] [--out OUT]

The first plays the greedy policy of the trained run in DIR (its last checkpoint; several runs
of one configuration, e.g. the seeds of ``train --seeds K``, share one compiled program); the second
plays uniformly random actions; the third the greedy expected-information-gain planner
(``agents.planning.planner``: K truths per candidate, C candidate actions per step). Writes
``OUT/eval.jsonl`` (OUT defaults to DIR; only with a single run), one line per game:
condition, actions, target_bits and mismatched_bits (lists, one entry per action),
nearest_start and nearest_end (the distance from the controlled puck to its nearest other
puck at the start and end of each action; null when no puck is controlled), done_step,
solved; then prints a one-line JSON summary per run. Usage errors exit with code 2.
Beside it, ``OUT/games.npz`` holds the same games frame by frame
(:class:`physim.gamelog.GameLog`, replayed by :mod:`experiments.gamelogs`; ``player`` names the
policy, ``meta`` holds its seed, split and per-step rewards), for every policy, discrete and
mouse: what :mod:`experiments.strategies` classifies.

``--search N`` plays a trained Q-network run (the belief agent's, for example) with
:func:`agents.planning.search.search_policy` instead of its greedy argmax: the network's N best actions,
each simulated over the M most probable hypotheses (``--search-hypotheses``, default 32) with
the most probable one as the truth, the best by that expected gain played. Its games go to
``DIR/search/eval.jsonl`` (or ``OUT/eval.jsonl``), so the greedy games in ``DIR/eval.jsonl``
stay as they are.

The free-mouse task (docs/mouse.md): a ``--run`` of ``experiments.train_mouse`` (its
config.json says ``"kind": "mouse_ppo"``) plays brax's deterministic policy of its latest
checkpoint on the mouse task; ``--model random_mouse`` plays uniform actions in [-1, 1]^3
(seeded by ``--seed``); ``--model scripted_mouse`` the hand-written controller of
:mod:`agents.mouse.scripted` (grab the nearest puck, fling it past the farthest, release
within ``--near`` metres of it; ``--past``: how far past it to aim; ``--aim uncertain``:
choose both pucks by what is least known of the task's property instead). Their rows (``agents.mouse.evaluation.game_records``) have
condition, actions ([vx, vy, button] per window), held, target_bits, mismatched_bits (per
10-frame window), done_step (windows), done_frame (interaction frames until 95%, or 960) and
solved.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import jax
import numpy as np

from agents import evaluation
from agents.curiosity import config as curiosity_config, play as curiosity_play
from agents.curiosity import training as curiosity_training
from agents.dqn import training
from agents.mouse import evaluation as mouse_evaluation, ppo as mouse_ppo, scripted as mouse_scripted
from agents.planning import planner, search
from agents.dqn.config import TrainConfig, make_config, make_env
from experiments import gamelogs, runs
from physim.conditions import SPLITS
from physim.observer import TARGETS

EVAL_MODELS = ("random", "eig", "random_mouse", "scripted_mouse")


def load_policy(run_dir: Path):
    """(TrainConfig, greedy policy) of the run in ``run_dir`` (its latest checkpoint)."""
    cfg, ts = load_train_state(run_dir)
    return cfg, evaluation.greedy_policy(ts.apply_fn, ts.params)


def load_train_state(run_dir: Path):
    """(TrainConfig, the Q-network's train state) of the run in ``run_dir`` (its latest
    checkpoint)."""
    cfg, carry = load_carry(run_dir)
    return cfg, carry.ts


def load_carry(run_dir: Path):
    """(TrainConfig, the whole training carry: network, replay, episodes) of the run in
    ``run_dir`` (its latest checkpoint)."""
    cfg = TrainConfig.from_json((run_dir / "config.json").read_text())
    if runs.latest_step(run_dir) is None:  # before the environment is built (seconds)
        raise FileNotFoundError(f"{run_dir}/checkpoint holds no checkpoint")
    env = make_env(cfg, "train")
    template = training.carry_shapes(cfg, env)
    mngr = runs.checkpoint_manager(run_dir)
    carry = runs.restore_checkpoint(mngr, template)
    mngr.close()
    if carry is None:
        raise FileNotFoundError(f"{run_dir}/checkpoint holds no checkpoint")
    return cfg, carry


def load_curiosity(run_dir: Path):
    """(CuriosityConfig, the Q-network's train state, the predictor's parameters) of the
    curiosity run in ``run_dir`` (its latest checkpoint)."""
    cfg = curiosity_config.CuriosityConfig.from_json((run_dir / "config.json").read_text())
    if runs.latest_step(run_dir) is None:
        raise FileNotFoundError(f"{run_dir}/checkpoint holds no checkpoint")
    template = curiosity_training.carry_shapes(cfg, curiosity_config.make_env(cfg, "train"))
    mngr = runs.checkpoint_manager(run_dir)
    carry = runs.restore_checkpoint(mngr, template)
    mngr.close()
    return cfg, carry.q, carry.predictor.params


def curiosity_out(run_dir: Path, cfg, task: str, preplay) -> Path:
    """Where a curiosity run's games go: DIR (its own task), DIR/<task> (the other task: its
    training does not depend on the task), then /preplay for the preplay policy's."""
    out = run_dir if task == cfg.task else run_dir / task
    return out / "preplay" if preplay else out


def evaluate_curiosity(cfg, q_ts, pred_params, split: str, seed: int, preplay=None,
                       player: str = ""):
    """A curiosity agent on every condition of ``split`` (greedy, or ``preplay`` N proposals):
    (the eval.jsonl rows, with each action's intrinsic rewards; the games as GameLogs)."""
    env = curiosity_config.make_env(cfg, split)
    conditions = np.arange(env.n_conditions)
    policy = "greedy" if preplay is None else "preplay"
    games = curiosity_play.play(cfg, env, q_ts, pred_params, jax.random.PRNGKey(seed),
                                conditions, policy, preplay or 1)
    name = player or (f"curiosity_{cfg.reward}" + ("+preplay" if preplay else ""))
    logs = gamelogs.discrete_logs(env, games, conditions, name,
                                  dict(seed=cfg.seed, eval_seed=seed, split=split))
    return curiosity_play.game_records(games, conditions), logs


def evaluate(cfg: TrainConfig, policy, split: str, seed: int, player: str = ""):
    """Play every condition of ``split``: (the eval.jsonl rows, the games as GameLogs)."""
    env = make_env(cfg, split)
    conditions = np.arange(env.n_conditions)
    games = evaluation.play(env, policy, jax.random.PRNGKey(seed), conditions)
    logs = gamelogs.discrete_logs(env, games, conditions, player or cfg.model,
                                  dict(seed=cfg.seed, eval_seed=seed, split=split))
    return evaluation.game_records(games, conditions), logs


def evaluate_mouse(cfg: mouse_ppo.MousePPOConfig, policy, split: str, seed: int,
                   player: str = ""):
    """Play every condition of ``split`` on the mouse task: (the eval.jsonl rows, the
    games as GameLogs)."""
    env = mouse_ppo.make_eval_env(cfg, split)
    conditions = np.arange(env.n_conditions)
    games = mouse_evaluation.play(env, policy, jax.random.PRNGKey(seed), conditions)
    logs = gamelogs.mouse_logs(env, games, conditions, player or "mouse",
                               dict(seed=cfg.seed, eval_seed=seed, split=split))
    return mouse_evaluation.game_records(games, conditions), logs


def summary(rows: list[dict]) -> dict:
    tgt = [sum(r["target_bits"]) for r in rows]
    mis = [sum(r["mismatched_bits"]) for r in rows]
    out = dict(games=len(rows), target_bits=float(np.mean(tgt)),
               mismatched_bits=float(np.mean(mis)),
               done_step=float(np.mean([r["done_step"] for r in rows])),
               solved=float(np.mean([r["solved"] for r in rows])))
    if rows and "done_frame" in rows[0]:
        out["done_frame"] = float(np.mean([r["done_frame"] for r in rows]))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.evaluate",
                                 description="Play a trained (or random) policy on a split.")
    ap.add_argument("--run", type=Path, nargs="+", help="training run directories")
    ap.add_argument("--model", choices=EVAL_MODELS, help="a policy without a run")
    ap.add_argument("--task", choices=TARGETS,
                    help="with --model; with --run of a curiosity run, the task its games are "
                         "scored on (default: the run's; another goes to DIR/<task>/)")
    ap.add_argument("--preplay", type=int, metavar="N",
                    help="with --run of a curiosity run: play the Q-network's N best actions "
                         "(645: all) ranked by the predictor's expected learning progress "
                         "(agents.curiosity.play); games in DIR/preplay/")
    ap.add_argument("--split", choices=SPLITS, default="test")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, help="output directory (default: the run's)")
    ap.add_argument("--hypotheses", default="reference", help="with --model")
    ap.add_argument("--frames", type=int, default=40, help="with --model")
    ap.add_argument("--top-k", type=int, default=planner.PlannerConfig.top_k,
                    help="with --model eig: truths per candidate (K)")
    ap.add_argument("--candidates", type=int, default=planner.PlannerConfig.n_candidates,
                    help="with --model eig: candidate actions per step (C, 645 = all)")
    ap.add_argument("--truths", choices=planner.TRUTH_MODES,
                    default=planner.PlannerConfig.truths, help="with --model eig")
    ap.add_argument("--search", type=int, metavar="N",
                    help="with --run: play the network's N best actions by a simulation over "
                         "the most probable hypotheses (agents.planning.search) instead of its argmax")
    ap.add_argument("--search-hypotheses", type=int, metavar="M",
                    default=search.SearchConfig.hypotheses,
                    help="with --search: hypotheses simulated per proposal")
    ap.add_argument("--near", type=float, default=None,
                    help="with --model scripted_mouse: release within this many metres "
                         "(default: agents.mouse.scripted.default_settings)")
    ap.add_argument("--past", type=float, default=None,
                    help="with --model scripted_mouse: aim this many metres past the target "
                         "(default: agents.mouse.scripted.default_settings)")
    ap.add_argument("--aim", choices=mouse_scripted.AIMS, default="far",
                    help="with --model scripted_mouse: fling at the farthest puck, or pick "
                         "the pucks by what is least known of the task's property")
    ap.add_argument("--obs-clip", type=float, default=None,
                    help="with --run of a mouse run: clip its normalised inputs to +-X "
                         "instead of what it trained with")
    ap.add_argument("--obs-min-std", type=float, default=None,
                    help="with --run of a mouse run: feed as 0 the inputs whose training std "
                         "is at most X (they never varied there) instead of its own setting")
    args = ap.parse_args(argv)
    runs.check_writable(ap, *([args.out] if args.out else args.run or []))
    for name in ("obs_clip", "obs_min_std"):
        if getattr(args, name) is not None and getattr(args, name) < 0:
            ap.error(f"--{name.replace('_', '-')} must be >= 0")
    if (args.run is None) == (args.model is None):
        ap.error("give exactly one of --run DIR or --model {" + ",".join(EVAL_MODELS) + "}")
    if args.search is not None:
        if args.run is None:
            ap.error("--search plays a trained run: give --run DIR")
        try:
            search.SearchConfig(proposals=args.search, hypotheses=args.search_hypotheses)
        except ValueError as e:
            ap.error(f"--search: {e}")
    if args.preplay is not None:
        if args.run is None or args.search is not None:
            ap.error("--preplay plays a curiosity run: give --run DIR, without --search")
        try:
            curiosity_play.check_policy("preplay", args.preplay)
        except ValueError as e:
            ap.error(f"--preplay: {e}")
    if args.run is not None:
        curious = [curiosity_config.is_curiosity_run(d) for d in args.run]
        if (args.task is not None or args.preplay is not None) and not all(curious):
            ap.error("--task and --preplay with --run work with curiosity runs only")
        if args.search is not None and any(curious):
            ap.error("--search plays a Q-network run on the observer's reward; for a "
                     "curiosity run use --preplay")
        if args.out is not None and len(args.run) > 1:
            ap.error("--out works with a single --run (each run's eval.jsonl goes into it)")
        for d in args.run:
            if not (d / "config.json").exists():
                ap.error(f"--run: no run in {d} (config.json missing)")
        jobs = []
        for d in args.run:
            try:
                if curiosity_config.is_curiosity_run(d):
                    cfg, q_ts, pred = load_curiosity(d)
                    task = args.task or cfg.task
                    out = curiosity_out(d, cfg, task, args.preplay) if args.out is None \
                        else args.out
                    cfg = dataclasses.replace(cfg, task=task)
                    jobs.append((cfg, (q_ts, pred, args.preplay), out, "curiosity"))
                    continue
                if mouse_ppo.is_mouse_run(d):
                    if args.search is not None:
                        ap.error(f"--search plays a Q-network run; {d} is a mouse run")
                    cfg, brax_policy = mouse_ppo.load_policy(d, obs_clip=args.obs_clip,
                                                             obs_min_std=args.obs_min_std)
                    jobs.append((cfg, mouse_evaluation.brax_policy(brax_policy),
                                 d if args.out is None else args.out, "mouse_ppo"))
                    if args.obs_clip is not None or args.obs_min_std is not None:
                        print(json.dumps(dict(run=str(d), obs_clip=cfg.obs_clip,
                                              obs_min_std=cfg.obs_min_std)))
                    continue
                if args.search is None:
                    cfg, policy = load_policy(d)
                    out, name = d if args.out is None else args.out, cfg.model
                else:
                    cfg, ts = load_train_state(d)
                    policy = search.search_policy(make_env(cfg, args.split), ts.apply_fn,
                                                  ts.params, proposals=args.search,
                                                  hypotheses=args.search_hypotheses)
                    out = d / "search" if args.out is None else args.out
                    name = f"{cfg.model}+search"
            except (FileNotFoundError, ValueError) as e:
                ap.error(f"--run: {e}")
            jobs.append((cfg, policy, out, name))
    else:
        if args.task is None:
            ap.error(f"--model {args.model} needs --task")
        if args.out is None:
            ap.error(f"--model {args.model} needs --out")
        try:
            if args.model.endswith("_mouse"):
                cfg = mouse_ppo.MousePPOConfig(task=args.task, seed=args.seed,
                                               hypotheses=args.hypotheses,
                                               eval_hypotheses=args.hypotheses)
            else:
                cfg = make_config("paper", task=args.task, seed=args.seed,
                                  hypotheses=args.hypotheses, n_frames=args.frames)
        except ValueError as e:
            ap.error(str(e))
        if args.model == "random_mouse":
            policy = mouse_evaluation.random_mouse_policy()
        elif args.model == "scripted_mouse":
            try:
                policy = mouse_scripted.scripted_mouse_policy(args.near, args.past, args.aim,
                                                              args.task)
            except ValueError as e:
                ap.error(f"--near / --past / --aim: {e}")
        elif args.model == "eig":
            try:
                policy = planner.eig_policy(make_env(cfg, args.split), top_k=args.top_k,
                                            n_candidates=args.candidates, truths=args.truths)
            except ValueError as e:
                ap.error(str(e))
        else:
            policy = evaluation.random_policy()
        jobs = [(cfg, policy, args.out, args.model)]
    for cfg, policy, out, name in jobs:
        play = evaluate_mouse if isinstance(cfg, mouse_ppo.MousePPOConfig) else evaluate
        player = f"{name}_{args.aim}" if name == "scripted_mouse" else name
        if name == "curiosity":
            q_ts, pred, preplay = policy
            rows, logs = evaluate_curiosity(cfg, q_ts, pred, args.split, args.seed, preplay)
        else:
            rows, logs = play(cfg, policy, args.split, args.seed, player)
        out.mkdir(parents=True, exist_ok=True)
        runs.atomic_write_text(out / "eval.jsonl", runs.jsonl_text(rows))
        gamelogs.write_games(out / gamelogs.GAMES_FILE, logs)
        print(json.dumps(dict(model=name, task=cfg.task, split=args.split, **summary(rows))))
    return 0


if __name__ == "__main__":
    sys.exit(main())

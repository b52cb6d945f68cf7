"""Reward fidelity: how the curiosity agents' intrinsic rewards track the exact observer's.

    python -m experiments.curiosity_fidelity --run DIR [DIR ...] --out FILE.json [--seed S]

For each curiosity run (``experiments.train --reward ...``) and both tasks, random actions
play the 20 test conditions (seed S + the run's seed) with the run's trained predictor
watching (:func:`agents.curiosity.play.play`, policy ``random``); every action then has both
intrinsic rewards (prediction error and learning progress, computed by the predictor alone)
and the exact observer's target and mismatched rewards (bits). Per task and per reward the
action pairs of all the runs given (pooled) are correlated: Pearson's r and Spearman's rho
(scipy), each intrinsic reward against the target and against the mismatched reward. The
runs given should share a reward (the seeds of one configuration): their predictors were
trained on that reward's agent's own data. Writes one JSON object (also printed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import jax
import numpy as np
from scipy import stats as sps

from agents.curiosity import config as curiosity_config, play as curiosity_play
from agents.curiosity.config import REWARDS
from experiments import runs
from physim.observer import TARGETS

EXACT = ("target_bits", "mismatched_bits")


def random_games(run_dir: Path, task: str, seed: int) -> list[dict]:
    """The run's predictor watching random play on the test conditions of ``task``: the
    games' rows (``agents.curiosity.play.game_records``)."""
    from experiments.evaluate import load_curiosity

    cfg, q_ts, pred = load_curiosity(run_dir)
    cfg = dataclasses.replace(cfg, task=task)
    env = curiosity_config.make_env(cfg, "test")
    conditions = np.arange(env.n_conditions)
    games = curiosity_play.play(cfg, env, q_ts, pred, jax.random.PRNGKey(seed + cfg.seed),
                                conditions, "random")
    return curiosity_play.game_records(games, conditions)


def correlations(rows: list[dict]) -> dict:
    """Per intrinsic reward and exact reward: Pearson r, Spearman rho (with p) over every
    action of the games ``rows``, and the number of actions."""
    out = {}
    for r in REWARDS:
        x = np.array([v for g in rows for v in g[r]], float)
        out[r] = {}
        for e in EXACT:
            y = np.array([v for g in rows for v in g[e]], float)
            pr, pp = sps.pearsonr(x, y)
            sr, sp = sps.spearmanr(x, y)
            out[r][e] = dict(pearson=float(pr), pearson_p=float(pp), spearman=float(sr),
                             spearman_p=float(sp), actions=int(len(x)))
    return out


def fidelity(run_dirs: list[Path], seed: int = 0, games_out=None) -> dict:
    """Correlations per task over the runs' random games (module docstring); ``games_out``:
    a function (run dir, task) -> folder where each run's games are written as eval.jsonl."""
    out = dict(runs=[str(d) for d in run_dirs], seed=seed, tasks={})
    for task in TARGETS:
        rows = []
        for d in run_dirs:
            games = random_games(d, task, seed)
            if games_out is not None:
                folder = games_out(d, task)
                folder.mkdir(parents=True, exist_ok=True)
                runs.atomic_write_text(folder / "eval.jsonl", runs.jsonl_text(games))
            rows += games
        out["tasks"][task] = correlations(rows)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.curiosity_fidelity",
                                 description="Correlate intrinsic rewards with the observer's.")
    ap.add_argument("--run", type=Path, nargs="+", required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    runs.check_writable(ap, args.out.parent)
    for d in args.run:
        if not curiosity_config.is_curiosity_run(d):
            ap.error(f"--run: {d} holds no curiosity run")
        if runs.latest_step(d) is None:
            ap.error(f"--run: {d} holds no checkpoint")
    out = fidelity(args.run, args.seed)
    runs.atomic_write_text(args.out, json.dumps(out, indent=1))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Does a belief network's ranking of actions carry to states it has not seen? An offline probe.

``python -m experiments.label_fit --run DIR [DIR ...] [--steps 12000] [--loss mse|centred]
[--holdout 0.2] [--set FIELD=VALUE ...] [--seed 0] [--out FILE]``

The runs must have been trained with labelled actions (``--set label_actions=M``, usually with
``label_hypotheses`` and ``label_top``): their replay buffers then hold, for every state the
run visited in the steps still there, M actions with their labels
(:func:`agents.dqn.training.labelled_groups`). The probe pools those states over the runs, holds
out a random ``--holdout`` share of them, and fits a *fresh* network of the runs' config
(changed by ``--set``, e.g. ``--set belief_head=sense``) to the labels of the others with Adam
(the config's learning rate), 16 states x M labels per step. Every ``--steps`` / 6 steps it
reports the mean over states of the rank correlation (Spearman) between the network's Q and
the labels of each state's uniformly drawn actions (those after the first ``label_top``), on
held-out and on fitted states. The greedy policy needs that order within a state; the squared
error also pays for the differences between states, which are 2-3 times larger
(docs/agents.md).

Each report also gives the *top regret*: the best of those labels minus the label of the
action with the largest Q, averaged over states (bits; what a greedy choice among them loses).
The first row gives the same two measures, on the held-out states, for a choice at random
(its regret: the best label minus the mean) and for :func:`pull_score`, a one-line hand-made
score, as yardsticks.

``--loss centred`` fits each state's labels minus their mean (the order within a state
only). The rows are printed as JSON lines and written to ``--out`` (atomically) if given.

Why: trained on such labels the belief agent ranks force's first actions better, but its games
are no shorter; this separates a network that cannot fit the labels from one whose fit does
not carry to new states, in minutes instead of a training run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
from scipy import stats

from agents.dqn import learner, training
from agents.dqn.factor_features import factor_features
from experiments import runs
from experiments.evaluate import load_carry
from experiments.train import parse_sets

LOSSES = ("mse", "centred")
STATES_PER_STEP = 16


def rank_agreement(q, labels) -> float:
    """Mean over rows of the Spearman correlation of q [S, K] with labels [S, K] (rows
    whose labels are all equal are left out); NaN if none is left."""
    r = [stats.spearmanr(a, b).statistic for a, b in zip(q, labels) if np.ptp(b) > 0]
    return float(np.mean(r)) if r else float("nan")


def top_regret(q, labels) -> float:
    """Mean over rows of the best label minus the label of the row's largest q (q, labels
    [S, K]): what a greedy choice among those K actions loses, in the labels' units."""
    q, labels = np.asarray(q), np.asarray(labels)
    pick = np.take_along_axis(labels, np.argmax(q, 1)[:, None], 1)[:, 0]
    return float(np.mean(labels.max(1) - pick))


def pull_score(obs, actions, frames_size: int, n_frames: int):
    """A one-line hand-made score to compare a network with: the grabbed puck's mass entropy
    times the cursor's distance from it (how hard the action throws what is unknown;
    :mod:`agents.dqn.factor_features`). obs [S, D], actions [S, K] -> [S, K] (0 for no grab)."""
    def one(o, a):
        pucks, _ = factor_features(o[frames_size:], n_frames, a)        # [K, 1, 4, F]
        return jnp.sum(pucks[:, 0, :, 0] * pucks[:, 0, :, 2], -1)
    f = jax.jit(jax.vmap(one))
    return np.concatenate([np.asarray(f(obs[c], actions[c]))
                           for c in np.array_split(np.arange(len(obs)), max(1, len(obs) // 1024))])


def fit(cfg, obs_size: int, obs, actions, labels, fitted, held_out, uniform: slice,
        steps: int, loss: str = "mse", seed: int = 0) -> list[dict]:
    """Fit a fresh network of ``cfg`` (model belief) to the labels of the ``fitted`` states
    (obs [S, D], actions and labels [S, M]; fitted, held_out: int index arrays into S);
    a report row every ``steps`` // 6 steps (at least every step)."""
    if loss not in LOSSES:
        raise ValueError(f"unknown loss {loss!r}: expected one of {LOSSES}")
    ts = learner.create_train_state(cfg, jax.random.PRNGKey(seed), obs_size)
    apply, tx = ts.apply_fn, optax.adam(cfg.learning_rate)

    def q_of(params, o, a):  # o [B, D], a [B, M] -> [B, M]
        return jax.vmap(lambda oo, aa: jax.vmap(lambda x: apply(params, oo, x))(aa))(o, a)

    def objective(params, o, a, y):
        q = q_of(params, o, a)
        if loss == "centred":
            q, y = q - q.mean(1, keepdims=True), y - y.mean(1, keepdims=True)
        return jnp.mean(jnp.square(q - y))

    @jax.jit
    def update(params, opt, o, a, y):
        value, grads = jax.value_and_grad(objective)(params, o, a, y)
        upd, opt = tx.update(grads, opt, params)
        return optax.apply_updates(params, upd), opt, value

    q_jit = jax.jit(q_of)

    def agreement(params, idx):  # (rank agreement, top regret) on the uniform draws
        q = np.concatenate([np.asarray(q_jit(params, obs[c], actions[c]))
                            for c in np.array_split(idx, max(1, len(idx) // 1024))])
        return (rank_agreement(q[:, uniform], labels[idx][:, uniform]),
                top_regret(q[:, uniform], labels[idx][:, uniform]))

    rng = np.random.default_rng(seed)
    params, opt = ts.params, tx.init(ts.params)
    every = max(1, steps // 6)
    rows = []
    for k in range(1, steps + 1):
        b = fitted[rng.integers(0, len(fitted), STATES_PER_STEP)]
        params, opt, value = update(params, opt, obs[b], actions[b], labels[b])
        if k % every == 0 or k == steps:
            (r_out, g_out), (r_fit, g_fit) = (agreement(params, held_out),
                                              agreement(params, fitted[:len(held_out)]))
            rows.append(dict(step=k, loss=float(value), held_out=r_out, fitted=r_fit,
                             held_out_regret=g_out, fitted_regret=g_fit))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.label_fit",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, nargs="+", required=True,
                    help="training runs with labelled actions (same task and settings)")
    ap.add_argument("--steps", type=int, default=12000, help="Adam steps")
    ap.add_argument("--loss", default="mse", choices=LOSSES)
    ap.add_argument("--holdout", type=float, default=0.2, help="share of states held out")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="change the fitted network's config (repeatable)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="JSONL file for the rows")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error(f"--steps must be >= 1, got {args.steps}")
    if not 0.0 < args.holdout < 1.0:
        ap.error(f"--holdout must be in (0, 1), got {args.holdout}")
    for d in args.run:
        if not (d / "config.json").is_file():
            ap.error(f"{d} is not a training run (no config.json)")
    overrides = parse_sets(ap, args.set)
    groups, cfg = [], None
    for d in args.run:
        try:
            c, carry = load_carry(d)
            if c.model != "belief":
                raise ValueError(f"{d} is a {c.model!r} run; the probe fits the belief network")
            groups.append(training.labelled_groups(c, carry.replay))
        except (FileNotFoundError, ValueError) as e:
            ap.error(f"--run: {e}")
        if cfg is not None and (c.task, c.hypotheses, c.n_frames, c.label_actions,
                                c.label_top) != (cfg.task, cfg.hypotheses, cfg.n_frames,
                                                 cfg.label_actions, cfg.label_top):
            ap.error("the runs must share task, hypotheses, frames, label_actions, label_top")
        cfg = c if cfg is None else cfg
    if cfg.label_top == cfg.label_actions:
        ap.error("the runs' labelled actions are all the network's own best (label_top = "
                 "label_actions): no uniform draws to rank")
    try:
        net_cfg = dataclasses.replace(cfg, **overrides)
    except ValueError as e:
        ap.error(str(e))
    obs, actions, labels = (np.concatenate(x) for x in zip(*groups))
    n = len(obs)
    perm = np.random.default_rng(args.seed).permutation(n)
    n_out = max(1, int(round(n * args.holdout)))
    if n - n_out < 1:
        ap.error(f"{n} labelled states: too few to hold out {args.holdout}")
    out, uni = np.sort(perm[:n_out]), slice(cfg.label_top, cfg.label_actions)
    rows = fit(net_cfg, obs.shape[1], obs, actions, labels, perm[n_out:], out, uni,
               args.steps, args.loss, args.seed)
    hand = pull_score(obs[out], actions[out], cfg.n_frames * 16, cfg.n_frames)[:, uni]
    y_out = labels[out][:, uni]
    head = dict(task=cfg.task, runs=[str(d) for d in args.run], states=n, held_out=n_out,
                labels_per_state=cfg.label_actions, label_top=cfg.label_top, loss=args.loss,
                set=overrides, within_state_sd=float(labels.std(1).mean()),
                between_state_sd=float(labels.mean(1).std()),
                random_regret=float(np.mean(y_out.max(1) - y_out.mean(1))),
                pull_score_held_out=rank_agreement(hand, y_out),
                pull_score_regret=top_regret(hand, y_out))
    text = "".join(json.dumps(r) + "\n" for r in [head] + rows)
    sys.stdout.write(text)
    if args.out is not None:
        runs.atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The paper's findings (docs/spec.md, section 6) as numbers from our records, each with its test.

All inputs are loaded records: ``metrics[task][model]`` = one metrics.jsonl row list per seed,
``games[task][policy]`` = one eval.jsonl row list per seed (test games). Tests pool the games of
all seeds (Welch's t-test, scipy); ``per_seed`` entries give each seed's mean so the spread over
seeds can be read too. :data:`PAPER` holds the paper's own numbers for the report.

The paper's information numbers are most likely nats (docs/spec.md, section 6); ours are bits.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from scipy import stats as sps

from experiments.figures import action_kinds
from experiments.stats import describe, per_game, welch
from physim.actions import EASING_NAMES

# What the paper reports (CogSci 2019, Results), for the report's side-by-side tables.
PAPER = dict(
    target_vs_mismatched=dict(target="3.1 +- 0.35", mismatched="2.7 +- 0.52",
                              test="t(18) = 2.4, p = 0.021"),
    mass_vs_force=dict(test="t(18) = 0.98, p = 0.32 (no difference)"),
    distance=dict(start="1.28 +- 0.24 m", end="1.01 +- 0.23 m", test="t(38) = 3.6, p < .001"),
    easing=dict(mass="bounce-out", force="cubic-in-out"),
    moving="moving chosen more often than staying",
    loss="RQN converges faster, with smaller and more stable loss than the MLPs",
    vs_random="trained agents beat random",
)
PAPER_EASING = PAPER["easing"]
ALPHA = 0.05


def _pool(per_seed: Sequence[Sequence[dict]]) -> list[dict]:
    return [g for rows in per_seed for g in rows]


def target_vs_mismatched(per_seed_games: Sequence[Sequence[dict]]) -> dict:
    """Target vs mismatched bits per test game (Welch), pooled over seeds."""
    g = per_game(_pool(per_seed_games))
    seeds = [per_game(rows) for rows in per_seed_games]
    return dict(target=describe(g["target_bits"]), mismatched=describe(g["mismatched_bits"]),
                welch=welch(g["target_bits"], g["mismatched_bits"]),
                per_seed=[dict(target=float(s["target_bits"].mean()),
                               mismatched=float(s["mismatched_bits"].mean())) for s in seeds])


def versus(a_games: Sequence[Sequence[dict]], b_games: Sequence[Sequence[dict]],
           k: int = 3) -> dict:
    """Policy A against policy B on the test games, per game statistic (Welch, pooled)."""
    a, b = per_game(_pool(a_games), k), per_game(_pool(b_games), k)
    return {m: dict(a=describe(a[m]), b=describe(b[m]), welch=welch(a[m], b[m]),
                    a_per_seed=[float(per_game(r, k)[m].mean()) for r in a_games])
            for m in a}


def side_by_side(games: Mapping[str, Sequence[Sequence[dict]]], ks=(1, 2, 3)) -> dict:
    """Every policy of one task beside random and the planner: actions to 95% (pooled over
    seeds; Welch against random and against "eig" where present) and target bits after each
    k in ``ks`` actions. ``games[policy]`` = per-seed eval rows."""
    out = {}
    pooled = {p: per_game(_pool(rows)) for p, rows in games.items()}
    for p, rows in games.items():
        d = pooled[p]["done_step"]
        row = dict(done_step=describe(d),
                   per_seed=[float(per_game(r)["done_step"].mean()) for r in rows],
                   bits_after={k: float(per_game(_pool(rows), k)[f"target_bits_at_{k}"].mean())
                               for k in ks}, n_games=int(d.size))
        for ref in ("random", "eig"):
            if ref in pooled and ref != p:
                row[f"vs_{ref}"] = welch(d, pooled[ref]["done_step"])
        if "eig" in pooled and p != "eig":
            row["ratio_to_eig"] = float(d.mean() / pooled["eig"]["done_step"].mean())
        out[p] = row
    return out


def distances(per_seed_games: Sequence[Sequence[dict]]) -> dict:
    """Distance from the controlled puck to its nearest other puck at the start and at the end
    of every control action of the test games: Welch's t-test (as the paper's t(38)) and the
    paired t-test (the same actions)."""
    start, end = [], []
    for g in _pool(per_seed_games):
        for s, e in zip(g["nearest_start"], g["nearest_end"]):
            if s is not None and e is not None:
                start.append(s)
                end.append(e)
    start, end = np.array(start), np.array(end)
    out = dict(n_control_actions=int(start.size))
    if start.size < 2:
        return out
    t, p = sps.ttest_rel(start, end)
    return dict(out, start=describe(start), end=describe(end), welch=welch(start, end),
                paired=dict(t=float(t), p=float(p)),
                closer_fraction=float(np.mean(end < start)))


def action_choices(per_seed_games: Sequence[Sequence[dict]]) -> dict:
    """Directions and easings chosen in the test games: the most frequent easing, and the
    fraction of actions that move the cursor (anything but stay)."""
    acts = [a for g in _pool(per_seed_games) for a in g["actions"]]
    direction, easing = action_kinds(acts)
    counts = np.bincount(easing[easing >= 0], minlength=len(EASING_NAMES))
    order = np.argsort(-counts, kind="stable")
    return dict(n_actions=len(acts), moving_fraction=float(np.mean(direction != 0)) if acts else 0.0,
                staying_fraction=float(np.mean(direction == 0)) if acts else 0.0,
                top_easings=[(EASING_NAMES[i], int(counts[i])) for i in order[:5] if counts[i]])


def loss_summary(per_seed_metrics: Sequence[Sequence[dict]], last: float = 0.2) -> dict:
    """Mean and standard deviation of the TD loss over the last ``last`` fraction of training
    (smaller = lower loss; sd = stability), per seed and their mean; and the mean loss of the
    first 10% (how far it fell). Episodes without updates (loss null) are left out."""
    out = []
    for rows in per_seed_metrics:
        # null before the replay buffer holds a batch
        loss = np.array([r["loss"] for r in rows if r["loss"] is not None])
        if loss.size == 0:
            loss = np.array([np.nan])
        n = max(1, int(round(len(loss) * last)))
        first = loss[:max(1, len(loss) // 10)]
        out.append(dict(first_mean=float(first.mean()), last_mean=float(loss[-n:].mean()),
                        last_sd=float(loss[-n:].std())))
    return dict(per_seed=out, **{k: float(np.mean([o[k] for o in out])) for k in out[0]})


def training_summary(per_seed_metrics: Sequence[Sequence[dict]], last: float = 0.2) -> dict:
    """Target bits, mismatched bits and actions per game over the last ``last`` of training."""
    keys = ("target_bits", "mismatched_bits", "steps")
    per = []
    for rows in per_seed_metrics:
        n = max(1, int(round(len(rows) * last)))
        per.append({k: float(np.mean([r[k] for r in rows[-n:]])) for k in keys})
    return dict(per_seed=per, **{k: float(np.mean([p[k] for p in per])) for k in keys})


def all_findings(metrics: Mapping[str, Mapping[str, Sequence[Sequence[dict]]]],
                 games: Mapping[str, Mapping[str, Sequence[Sequence[dict]]]],
                 focus: str = "rqn") -> dict:
    """Every statistic of the report. ``games[task]`` holds the trained models, "random" and
    (optionally) "eig"; ``focus`` is the model the paper analyses in detail (the RQN)."""
    tasks = list(games)
    out = dict(focus=focus, tasks={})
    for task in tasks:
        t = out["tasks"][task] = {}
        g = games[task]
        t["target_vs_mismatched"] = {p: target_vs_mismatched(rows) for p, rows in g.items()}
        t["vs_random"] = {p: versus(rows, g["random"]) for p, rows in g.items() if p != "random"}
        t["side_by_side"] = side_by_side(g)
        if "eig" in g and focus in g:
            t["focus_vs_eig"] = versus(g[focus], g["eig"])
        t["distance"] = {p: distances(rows) for p, rows in g.items()}
        t["choices"] = {p: action_choices(rows) for p, rows in g.items()}
        t["loss"] = {m: loss_summary(rows) for m, rows in metrics.get(task, {}).items()}
        t["training"] = {m: training_summary(rows) for m, rows in metrics.get(task, {}).items()}
    if all(focus in games[t] for t in ("mass", "force") if t in games) and len(tasks) == 2:
        a = per_game(_pool(games["mass"][focus]))["target_bits"]
        b = per_game(_pool(games["force"][focus]))["target_bits"]
        out["mass_vs_force"] = dict(mass=describe(a), force=describe(b), welch=welch(a, b))
        out["distance_both_tasks"] = distances(
            [rows for t in ("mass", "force") for rows in games[t][focus]])
    return out

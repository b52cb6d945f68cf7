"""The paper's Figures 3 and 4 from run directories' records (matplotlib, Agg, small PNGs).

Every function takes already-loaded records (lists of metrics / eval.jsonl rows), draws one
figure and writes it atomically to ``path``. Curves of several seeds are their mean with the
min-max band over seeds; per-game test curves are the mean with a +-1 sd band over games.

* :func:`training_curves` (Figures 3a and 3b): target (solid) and mismatched (dashed) bits per
  training game, EWMA of span 10, one colour per model; the random baseline, which does not
  train, is the mean of its games on the training conditions (horizontal lines). A second panel
  shows the actions per game, which is what separates policies here: a game ends once 95% of
  the target entropy is found, so every policy that gets there ends near 0.95 x 5 bits.
* :func:`loss_curves` (Figure 3c): TD loss per training game (EWMA, span 10), both tasks.
* :func:`cumulative_reward` (Figure 3d): cumulative target bits over the actions of the test
  games, for each model, the random baseline and the EIG planner.
* :func:`direction_histogram` (Figure 4a): how often each direction (stay, the four straight
  moves, the four quadrants) was chosen in the test games, stacked by task.
* :func:`easing_histogram` (Figures 4b, 4c): how often each easing function was chosen.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.signal import lfilter  # noqa: E402

from experiments import runs  # noqa: E402
from physim.actions import EASING_NAMES, N_OBJECTS, N_STRAIGHT, QUADRANT_SIGNS, STRAIGHT_NAMES  # noqa: E402

DPI = 80
COLORS = dict(mlp="tab:blue", mlp_target="tab:orange", rqn="tab:green", random="tab:gray",
              eig="tab:purple", belief="tab:red", belief_search="tab:brown")
LABELS = dict(mlp="MLP", mlp_target="MLP + target", rqn="RQN", random="random",
              eig="EIG planner", belief="belief", belief_search="belief + search")
SIDE_BY_SIDE = ("random", "mlp", "mlp_target", "rqn", "belief", "belief_search", "eig")
"""The policies of the side-by-side table and figure, in their order."""
DIRECTION_NAMES = STRAIGHT_NAMES + tuple(
    f"({'+' if sx > 0 else '-'}x,{'+' if sy > 0 else '-'}y)" for sx, sy in QUADRANT_SIGNS)


def ewma(x, span: int = 10) -> np.ndarray:
    """Exponentially weighted moving average, pandas' ``ewm(span).mean()`` (adjust=True):
    weights (1 - alpha)^i over the past, alpha = 2 / (span + 1), normalised over the values
    present. None / NaN entries (the loss before the replay buffer holds a batch) are
    skipped; NaN until the first value. float [T]."""
    x = np.array([np.nan if v is None else v for v in x], float)
    valid = ~np.isnan(x)
    a = 2.0 / (span + 1.0)
    den = lfilter([1.0], [1.0, a - 1.0], valid.astype(float))
    num = lfilter([1.0], [1.0, a - 1.0], np.where(valid, x, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


def _save(fig, path: Path) -> None:
    def write(tmp):
        fig.savefig(tmp, dpi=DPI, format="png", bbox_inches="tight")
    runs.atomic_write(path, write)
    plt.close(fig)


def _seed_curves(metric_runs: Sequence[Sequence[dict]], key: str, span: int) -> np.ndarray:
    """float [seeds, T]: the EWMA of ``key`` per seed, cut to the shortest run."""
    n = min(len(m) for m in metric_runs)
    return np.stack([ewma([r[key] for r in m[:n]], span) for m in metric_runs])


def _band(ax, curves: np.ndarray, color, label=None, ls="-") -> None:
    x = np.arange(1, curves.shape[1] + 1)
    ax.plot(x, curves.mean(0), color=color, ls=ls, lw=1.2, label=label)
    if curves.shape[0] > 1:
        ax.fill_between(x, curves.min(0), curves.max(0), color=color, alpha=0.2, lw=0)


def training_curves(path: Path, task: str, metrics: Mapping[str, Sequence[Sequence[dict]]],
                    random_games: Sequence[dict], random_split: str = "training",
                    span: int = 10) -> None:
    """Figure 3a / 3b. ``metrics[model]`` = one metrics.jsonl row list per seed;
    ``random_games`` = eval.jsonl rows of random play on the ``random_split`` conditions."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for model, per_seed in metrics.items():
        c = COLORS[model]
        _band(top, _seed_curves(per_seed, "target_bits", span), c, f"{LABELS[model]} target")
        _band(top, _seed_curves(per_seed, "mismatched_bits", span), c,
              f"{LABELS[model]} mismatched", ls="--")
        _band(bottom, _seed_curves(per_seed, "steps", span), c, LABELS[model])
    if random_games:
        tgt = np.mean([sum(g["target_bits"]) for g in random_games])
        mis = np.mean([sum(g["mismatched_bits"]) for g in random_games])
        steps = np.mean([g["done_step"] for g in random_games])
        lab = f"random ({random_split} games)"
        top.axhline(tgt, color=COLORS["random"], lw=1.2, label=f"{lab} target")
        top.axhline(mis, color=COLORS["random"], lw=1.2, ls="--", label=f"{lab} mismatched")
        bottom.axhline(steps, color=COLORS["random"], lw=1.2, label=lab)
    top.set_ylabel("bits per game (EWMA)")
    top.set_title(f"{task} task: reward per training game")
    top.legend(fontsize=7, ncol=2)
    bottom.set_ylabel("actions per game (EWMA)")
    bottom.set_xlabel("training game")
    bottom.legend(fontsize=7)
    _save(fig, path)


def loss_curves(path: Path, metrics: Mapping[str, Mapping[str, Sequence[Sequence[dict]]]],
                span: int = 10) -> None:
    """Figure 3c. ``metrics[task][model]`` = one metrics row list per seed."""
    tasks = list(metrics)
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.5), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for model, per_seed in metrics[task].items():
            _band(ax, _seed_curves(per_seed, "loss", span), COLORS[model], LABELS[model])
        ax.set_yscale("log")
        ax.set_title(f"{task} task: training loss")
        ax.set_xlabel("training game")
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("mean TD loss per game (EWMA)")
    _save(fig, path)


def cumulative_reward(path: Path, games: Mapping[str, Mapping[str, Sequence[dict]]],
                      threshold: float, n_actions: int = 24) -> None:
    """Figure 3d. ``games[task][policy]`` = eval.jsonl rows (seeds pooled)."""
    from experiments.stats import cumulative

    tasks = list(games)
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.5), squeeze=False)
    x = np.arange(1, n_actions + 1)
    for ax, task in zip(axes[0], tasks):
        for policy, rows in games[task].items():
            if not rows:
                continue
            c = cumulative(rows, n_actions)
            m, s = c.mean(0), c.std(0)
            ax.plot(x, m, color=COLORS[policy], lw=1.2, label=f"{LABELS[policy]} ({len(rows)})")
            ax.fill_between(x, m - s, m + s, color=COLORS[policy], alpha=0.15, lw=0)
        ax.axhline(threshold, color="k", lw=0.6, ls=":")
        ax.set_title(f"{task} task: test games")
        ax.set_xlabel("action")
        ax.legend(fontsize=7, loc="lower right")
    axes[0][0].set_ylabel("cumulative target bits")
    _save(fig, path)


def agents_bars(path: Path, games: Mapping[str, Mapping[str, Sequence[dict]]]) -> None:
    """Actions to 95% of the target entropy per policy and task: mean +- 1 sd over the pooled
    test games (24 when a game times out), policies in :data:`SIDE_BY_SIDE` order."""
    tasks = list(games)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.2), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        names = [p for p in SIDE_BY_SIDE if games[task].get(p)]
        done = [np.array([g["done_step"] for g in games[task][p]], float) for p in names]
        x = np.arange(len(names))
        ax.bar(x, [d.mean() for d in done], yerr=[d.std() for d in done], capsize=3,
               color=[COLORS[p] for p in names])
        ax.set_xticks(x, [LABELS[p] for p in names], rotation=30, ha="right", fontsize=8)
        ax.set_title(f"{task} task: test games")
    axes[0][0].set_ylabel("actions to 95% of the target entropy")
    _save(fig, path)


def action_kinds(actions) -> tuple[np.ndarray, np.ndarray]:
    """(direction [n] in 0..8: stay, up, down, right, left, quadrants 0..3; easing [n] in
    0..30, -1 for the straight moves and staying) of actions int [n]."""
    kind = np.asarray(actions, int) // N_OBJECTS
    eased = kind >= N_STRAIGHT
    direction = np.where(eased, N_STRAIGHT + (kind - N_STRAIGHT) % 4, kind)
    easing = np.where(eased, (kind - N_STRAIGHT) // 4, -1)
    return direction, easing


def direction_histogram(path: Path, actions: Mapping[str, Sequence[int]]) -> None:
    """Figure 4a. ``actions[task]`` = every action of the test games of that task."""
    fig, ax = plt.subplots(figsize=(7, 3))
    bottom = np.zeros(len(DIRECTION_NAMES))
    for task, acts in actions.items():
        counts = np.bincount(action_kinds(acts)[0], minlength=len(DIRECTION_NAMES))
        ax.bar(DIRECTION_NAMES, counts, bottom=bottom, label=task)
        bottom += counts
    ax.set_ylabel("actions in test games")
    ax.set_title("directions chosen (stay = the cursor does not move)")
    ax.tick_params(axis="x", labelsize=7)
    ax.legend(fontsize=7)
    _save(fig, path)


def easing_histogram(path: Path, task: str, actions: Sequence[int], paper_pick: str) -> None:
    """Figure 4b / 4c: counts of the easing functions among the eased actions; the paper's most
    frequent one (``paper_pick``) is outlined in red."""
    easing = action_kinds(actions)[1]
    counts = np.bincount(easing[easing >= 0], minlength=len(EASING_NAMES))
    fig, ax = plt.subplots(figsize=(8, 3))
    bars = ax.bar(EASING_NAMES, counts, color="tab:blue")
    bars[EASING_NAMES.index(paper_pick)].set_edgecolor("red")
    bars[EASING_NAMES.index(paper_pick)].set_linewidth(2)
    ax.set_title(f"{task} task: easing functions chosen (red outline: the paper's most "
                 f"frequent, {paper_pick})")
    ax.set_ylabel("actions")
    ax.tick_params(axis="x", rotation=90, labelsize=7)
    _save(fig, path)

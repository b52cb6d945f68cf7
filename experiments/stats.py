"""Compare evaluations: per-game statistics of eval.jsonl files and Welch t-tests (scipy).

    python -m experiments.stats A/eval.jsonl B/eval.jsonl [--k 3] [--by-condition]

Prints one JSON line: for each file the mean and standard deviation of the per-game target
bits, mismatched bits, actions taken (done_step) and target bits after the first k actions;
then Welch's t-test (unequal variances) of A against B on each. With ``--by-condition``
also, per test condition, each file's mean actions over its games there, and which
conditions A needs fewer, as many or more actions on (:func:`by_condition`): where a
policy beats another, not only whether. Because an episode stops once
95% of the target entropy is found, target bits per game saturate near 0.95 x 5 bits for any
policy that gets there within 24 actions; how *fast* it gets there (done_step, bits after k
actions) is what tells policies apart.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats as sps

from experiments.runs import read_jsonl


def per_game(rows: list[dict], k: int = 3) -> dict[str, np.ndarray]:
    """float arrays [games]: target_bits, mismatched_bits, done_step, target_bits_at_k."""
    return dict(
        target_bits=np.array([sum(r["target_bits"]) for r in rows]),
        mismatched_bits=np.array([sum(r["mismatched_bits"]) for r in rows]),
        done_step=np.array([r["done_step"] for r in rows], float),
        **{f"target_bits_at_{k}": np.array([sum(r["target_bits"][:k]) for r in rows])})


def cumulative(rows: list[dict], n: int = 24) -> np.ndarray:
    """float [games, n]: summed target bits after each action (flat after the game ended)."""
    out = np.zeros((len(rows), n))
    for i, r in enumerate(rows):
        c = np.cumsum(r["target_bits"])
        out[i, :len(c)] = c
        out[i, len(c):] = c[-1] if len(c) else 0.0
    return out


def welch(a: np.ndarray, b: np.ndarray) -> dict:
    """Welch's t-test of mean(a) vs mean(b): t, p (two-sided), the difference of means."""
    t, p = sps.ttest_ind(a, b, equal_var=False)
    return dict(t=float(t), p=float(p), diff=float(np.mean(a) - np.mean(b)))


def describe(x: np.ndarray) -> dict:
    return dict(mean=float(np.mean(x)), sd=float(np.std(x, ddof=1)) if len(x) > 1 else 0.0)


def compare(a_rows: list[dict], b_rows: list[dict], k: int = 3) -> dict:
    a, b = per_game(a_rows, k), per_game(b_rows, k)
    return dict(a={m: describe(v) for m, v in a.items()},
                b={m: describe(v) for m, v in b.items()},
                welch={m: welch(a[m], b[m]) for m in a})


def by_condition(a_rows: list[dict], b_rows: list[dict]) -> dict:
    """Per condition (games of several seeds pooled): A's and B's mean done_step, the
    conditions where A's mean is below, equal to or above B's (sorted lists of condition
    indices), and how many of A's single games took fewer / as many actions as B's mean on
    their condition. Only conditions that both files played count; ``only_a`` and
    ``only_b`` list the others."""
    def means(rows):
        games: dict[int, list[float]] = {}
        for r in rows:
            games.setdefault(int(r["condition"]), []).append(float(r["done_step"]))
        return games
    ga, gb = means(a_rows), means(b_rows)
    both = sorted(set(ga) & set(gb))
    ma = {c: float(np.mean(ga[c])) for c in both}
    mb = {c: float(np.mean(gb[c])) for c in both}
    return dict(
        mean_a={str(c): ma[c] for c in both}, mean_b={str(c): mb[c] for c in both},
        fewer=[c for c in both if ma[c] < mb[c]], equal=[c for c in both if ma[c] == mb[c]],
        more=[c for c in both if ma[c] > mb[c]],
        games_fewer=int(sum(x < mb[c] for c in both for x in ga[c])),
        games_equal=int(sum(x == mb[c] for c in both for x in ga[c])),
        games=int(sum(len(ga[c]) for c in both)),
        only_a=sorted(set(ga) - set(gb)), only_b=sorted(set(gb) - set(ga)))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.stats",
                                 description="Welch t-tests between two eval.jsonl files.")
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--k", type=int, default=3, help="bits after the first k actions")
    ap.add_argument("--by-condition", action="store_true",
                    help="also each condition's mean actions and where A needs fewer")
    args = ap.parse_args(argv)
    for p in (args.a, args.b):
        if not p.is_file():
            ap.error(f"no such file: {p}")
    a_rows, b_rows = read_jsonl(args.a), read_jsonl(args.b)
    out = compare(a_rows, b_rows, args.k)
    if args.by_condition:
        out["by_condition"] = by_condition(a_rows, b_rows)
    print(json.dumps(dict(files=[str(args.a), str(args.b)], **out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

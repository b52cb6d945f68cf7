"""The numbers docs/observer.md quotes from the pruning benchmark are the ones in its run's file,
docs/results/observer/prune_benchmark.jsonl (one line per
``python -m experiments.dev.prune_benchmark`` call, with the command that printed it)."""

import json
import re
from pathlib import Path

from physim.observer import PRUNE_MARGIN

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "observer.md").read_text()
RUNS = [json.loads(line) for line in
        (ROOT / "docs" / "results" / "observer" / "prune_benchmark.jsonl").read_text().splitlines()]


def repeats(d) -> int:
    """How many alternate timings a games line's median is of (its ``--repeat``)."""
    return int(re.search(r"--repeat (\d+)", d["command"]).group(1))


def prune_rows(runs) -> list[str]:
    """docs/observer.md's table rows from the benchmark's lines."""
    by = {(d["what"], d.get("policy"), d["task"]): d for d in runs}
    tr = by[("train", None, "mass")]
    rm, rf, eig = (by[("games", p, t)] for p, t in (("random", "mass"), ("random", "force"),
                                                      ("eig", "mass")))

    def cmd(d):
        return d["command"].split("prune_benchmark ")[1]

    def exact(d):
        return (f"same actions; rewards within {d['max_reward_diff_bits']:.1e} bits, "
                f"marginals within {d['max_marginal_tv']:.1e}")

    return [
        f"| `{cmd(tr)}` (fast-preset training) | {tr['ratio']:.2f}x the environment steps per "
        f"second (median of {tr['rounds']} rounds) | |",
        f"| `{cmd(rm)}` (20 test games) | {rm['speedup']:.2f}x faster once compiled (`--task "
        f"force`: {rf['speedup']:.2f}x; medians of {repeats(rm)}) | {exact(rm)} |",
        f"| `{cmd(eig)}` (the planner's 20 games) | {eig['speedup']:.2f}x (one timing each) | "
        f"{exact(eig)} |",
    ]


def test_prune_benchmark_table_is_the_runs():
    for line in prune_rows(RUNS):
        assert line in DOC, line
    games = [d for d in RUNS if d["what"] == "games"]
    (alive,) = [d for d in RUNS if d["what"] == "alive"]
    margin = str(PRUNE_MARGIN)  # the observer's margin, the one the docs quote
    counts = alive["alive_before_action"][margin]
    listed = ", ".join(f"{c:.0f}" for c in counts[:-1]) + f" and {counts[-1]:.0f}"
    text = " ".join(DOC.split())
    share = 100 * alive["share_of_first_8"][margin]
    assert (f"averaged over the games still playing, are {listed}; the first 8 actions simulate "
            f"{share:.1f}% of what the full computation would") in text
    assert len(games) == 3 and all(d["games_with_other_actions"] == 0 for d in games)
    assert repeats(games[0]) == repeats(games[1]) == 5  # the random games' medians

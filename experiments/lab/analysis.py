"""A worked pandas analysis of a study's export: ``python -m experiments.lab.analysis DIR``.

DIR holds ``trials.csv`` and ``frames.csv`` from ``python -m experiments.lab export --db DB
--out DIR`` (or the researcher routes of the same names). It prints, with the pandas code that
computes each (docs/lab.md walks through it):

* trials per participant and task, and the share of correct judgments per task (``correct``
  is True / False for the A-B questions, the share of pucks or pairs right for physim's);
* mean confidence of correct and incorrect judgments (A-B questions) or its correlation with
  the share right (physim's questions);
* per trial, from the frames: grabs (a held puck appearing), the share of frames with a puck
  held, the cursor's path length, and the largest puck speed; then their means per task.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd


def load(folder) -> tuple[pd.DataFrame, pd.DataFrame]:
    folder = Path(folder)
    for name in ("trials.csv", "frames.csv"):
        if not (folder / name).exists():
            raise SystemExit(f"{folder / name} is missing: run python -m experiments.lab "
                             f"export --db DB --out {folder}")
    trials = pd.read_csv(folder / "trials.csv")
    frames = pd.read_csv(folder / "frames.csv")
    return trials, frames


def per_trial(frames: pd.DataFrame) -> pd.DataFrame:
    """Grabs, share held, cursor path (m) and largest puck speed (m/s) of every trial."""
    f = frames.sort_values(["trial_id", "frame"])
    held = f["held"] > 0
    f = f.assign(grab=held & ~held.groupby(f["trial_id"]).shift(fill_value=False),
                 step=np.hypot(f.groupby("trial_id")["cursor_x"].diff(),
                               f.groupby("trial_id")["cursor_y"].diff()).fillna(0.0),
                 speed=np.max([np.hypot(f[f"vel{k}_x"], f[f"vel{k}_y"]) for k in range(1, 5)],
                              axis=0))
    return f.groupby("trial_id").agg(grabs=("grab", "sum"), held_share=("held", lambda h: (h > 0).mean()),
                                     cursor_path_m=("step", "sum"), top_speed=("speed", "max"))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="an export folder (trials.csv, frames.csv)")
    args = ap.parse_args(argv)
    trials, frames = load(args.folder)
    trials = trials[trials["practice"] == 0]
    if trials.empty:
        raise SystemExit("no test (non-practice) trials in the export")
    pd.set_option("display.width", 120)
    print(f"{len(trials)} test trials of {trials['participant'].nunique()} participants\n")
    print(trials.groupby("task").agg(trials=("trial_id", "size"),
                                     participants=("participant", "nunique"),
                                     correct=("correct", lambda c: c.astype(float).mean()),
                                     confidence=("confidence", "mean")).round(3), "\n")
    ab = trials["answer"].map(lambda a: "choice" in json.loads(a))
    if ab.any():
        t = trials[ab].assign(correct=trials.loc[ab, "correct"].astype(str) == "True")
        print("mean confidence by correctness (A-B questions):")
        print(t.groupby(["task", "correct"])["confidence"].mean().round(1).unstack(), "\n")
    if (~ab).any():
        t = trials[~ab]
        r = t.groupby("task").apply(lambda g: g["confidence"].corr(g["correct"].astype(float)),
                                    include_groups=False)
        print("correlation of confidence with the share right (physim's questions):")
        print(r.round(3).to_string(), "\n")
    acts = per_trial(frames[frames["trial_id"].isin(trials["trial_id"])])
    both = trials.set_index("trial_id").join(acts)
    print("what people did, per trial (means by task):")
    print(both.groupby("task")[["grabs", "held_share", "cursor_path_m", "top_speed"]]
          .mean().round(2))


if __name__ == "__main__":
    main()

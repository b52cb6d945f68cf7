"""Derive physim's Bramley et al. (2018) tables from the authors' public Exp 2 trial table.

    python -m experiments.dev.bramley_tables --exp2 PATH/exp2_active_trials.csv

The input is the one-row-per-trial table of paper Exp 2 (built from the authors' repository
``neilbramley/active_physics``, ``data/exp2.rdata``, with each trial's frame-1 state from
``mingxuanM/physics_learning_rl``). It writes, under ``physim/data/``:

* ``bramley2018_conditions.csv``: the 360 distinct start states (participant x world), with
  the truth: participant, world_id, m1..m4, lf1..lf6, x1, y1, vx1, vy1, ..., vy4;
* ``bramley2018_answers.csv``: the 800 trials' answers: participant, order, practice,
  world_id, question (mass or force), answer, confidence, correct.

Both are derived tables (no recordings), shipped with the citation (physim.bramley.CITATION).
"""

from __future__ import annotations

import argparse
import csv
import io
import os

from physim import bramley
from physim.atomic_files import atomic_write_text


def _write(path, header, rows):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--exp2", required=True, help="exp2_active_trials.csv")
    args = ap.parse_args(argv)
    if not os.path.exists(args.exp2):
        raise SystemExit(f"no such file: {args.exp2}")
    with open(args.exp2, newline="") as f:
        trials = list(csv.DictReader(f))
    states, seen = [], set()
    for r in trials:
        key = (r["P"], int(r["worldId"]))
        row = ([r["P"], int(r["worldId"])]
               + [r[k] for k in ("massA_o1", "massB_o2", "mass_o3", "mass_o4")]
               + [float(r[f"lf{k}"]) for k in range(1, 7)]
               + [r[f"frame1_o{k}.{c}"] for k in range(1, 5) for c in ("x", "y", "vx", "vy")])
        if key in seen:
            continue
        seen.add(key)
        states.append(row)
    states.sort(key=lambda r: (r[0], r[1]))
    header = (["participant", "world_id", "m1", "m2", "m3", "m4"]
              + [f"lf{k}" for k in range(1, 7)]
              + [f"{c}{k}" for k in range(1, 5) for c in ("x", "y", "vx", "vy")])
    _write(bramley.CONDITIONS_FILE, header, states)
    question = {"mass": "mass", "relationship": "force"}
    answers = [[r["P"], int(r["order"]), int(r["practice"]), int(r["worldId"]),
                question[r["question"]], r["answer"], float(r["conf"]), int(r["cor"])]
               for r in trials]
    _write(bramley.ANSWERS_FILE, ["participant", "order", "practice", "world_id", "question",
                                  "answer", "confidence", "correct"], answers)
    print(f"wrote {len(states)} start states and {len(answers)} answers to {bramley.DATA_DIR}")


if __name__ == "__main__":
    main()

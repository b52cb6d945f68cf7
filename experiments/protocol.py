"""The paper's full training protocol: 3 models x 2 tasks, then greedy test games, timed.

    python -m experiments.protocol --preset {paper,fast} [--episodes 1000] [--seed S]
        [--jobs J] --out DIR

Trains every model on every task into ``DIR/<task>_<model>`` (``experiments.train``, each in
its own process, J at a time: one training process keeps about one core busy, so J = 2 uses
both cores of a 2-core machine), evaluates each greedy policy and the random baseline on the
20 test conditions (``DIR/<task>_<model>/eval.jsonl``, ``DIR/<task>_random/eval.jsonl``), and
writes ``DIR/protocol.json``: the wall time of each run and of the whole protocol, and the
test-game statistics against random (Welch t-tests, :mod:`experiments.stats`). Runs that
already finished are reused (their wall time is then not counted); interrupted ones resume.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from agents.config import PRESETS
from agents.networks import MODELS
from experiments import runs, stats
from physim.observer import TARGETS


def _run(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", *cmd], capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return time.perf_counter() - t0


def _finished(run_dir: Path, episodes: int) -> bool:
    return len(runs.read_jsonl(run_dir / "metrics.jsonl")) >= episodes


def train_and_evaluate(out: Path, task: str, model: str, preset: str, episodes: int,
                       seed: int, extra: list[str]) -> dict:
    d = out / f"{task}_{model}"
    wall = None
    if not _finished(d, episodes):
        cmd = ["experiments.train", "--task", task, "--model", model, "--preset", preset,
               "--episodes", str(episodes), "--seed", str(seed), "--out", str(d),
               "--no-progress", *extra]
        if (d / "config.json").exists():
            cmd = ["experiments.train", "--resume", "--seed", str(seed), "--episodes",
                   str(episodes), "--out", str(d), "--no-progress"]
        wall = _run(cmd)
    _run(["experiments.evaluate", "--run", str(d), "--split", "test"])
    return dict(task=task, model=model, run=str(d), train_wall_s=wall)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.protocol",
                                 description="3 models x 2 tasks, trained, tested, timed.")
    ap.add_argument("--preset", choices=PRESETS, default="fast")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--models", nargs="+", choices=MODELS, default=list(MODELS))
    ap.add_argument("--tasks", nargs="+", choices=TARGETS, default=list(TARGETS))
    ap.add_argument("--out", type=Path, required=True)
    args, extra = ap.parse_known_args(argv)
    if args.episodes < 1 or args.jobs < 1:
        ap.error("--episodes and --jobs must be >= 1")
    t0 = time.perf_counter()
    jobs = [(t, m) for t in args.tasks for m in args.models]
    with ThreadPoolExecutor(args.jobs) as pool:
        done = list(pool.map(lambda tm: train_and_evaluate(
            args.out, tm[0], tm[1], args.preset, args.episodes, args.seed, extra), jobs))
        for t in args.tasks:
            d = args.out / f"{t}_random"
            if not (d / "eval.jsonl").exists():
                _run(["experiments.evaluate", "--model", "random", "--task", t, "--seed",
                      str(args.seed), "--out", str(d)])
    wall = time.perf_counter() - t0
    for r in done:
        a = runs.read_jsonl(Path(r["run"]) / "eval.jsonl")
        b = runs.read_jsonl(args.out / f"{r['task']}_random" / "eval.jsonl")
        r["test_vs_random"] = stats.compare(a, b)
    result = dict(preset=args.preset, episodes=args.episodes, seed=args.seed, jobs=args.jobs,
                  wall_s=round(wall, 1), runs=done)
    runs.atomic_write_text(args.out / "protocol.json", json.dumps(result, indent=1))
    print(json.dumps(dict(preset=args.preset, episodes=args.episodes, jobs=args.jobs,
                          wall_s=round(wall, 1),
                          train_wall_s={f"{r['task']}_{r['model']}": r["train_wall_s"]
                                        for r in done})))
    return 0


if __name__ == "__main__":
    sys.exit(main())

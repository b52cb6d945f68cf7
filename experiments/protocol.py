"""The paper's full training protocol: 3 models x 2 tasks, then greedy test games, timed.

    python -m experiments.protocol --preset {paper,fast} [--episodes 1000] [--seed S]
        [--jobs J] [--models M ...] [--tasks T ...] [--no-progress] --out DIR

Other options go to ``experiments.train`` as they are.

Trains every model on every task into ``DIR/<task>_<model>`` (``experiments.train``) and
evaluates each greedy policy and the random baseline on the 20 test conditions
(``DIR/<task>_<model>/eval.jsonl``, ``DIR/<task>_random/eval.jsonl``): one job per model and
task (train, then its test games) and one per random baseline, J at a time in worker
processes (:mod:`experiments.workers`: one training process keeps about one core busy, so
J = 2 uses both cores of a 2-core machine). Writes ``DIR/protocol.json``: the wall time of
each job and of the whole protocol, and the test-game statistics against random (Welch
t-tests, :mod:`experiments.stats`). Runs that already finished are reused (their training
time is then not counted); interrupted ones resume.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from agents.dqn.config import PRESETS
from agents.dqn.networks import MODELS, PAPER_MODELS
from experiments import runs, stats
from experiments.workers import run_module, run_pool
from physim.observer import TARGETS


def _finished(run_dir: Path, episodes: int) -> bool:
    return len(runs.read_jsonl(run_dir / "metrics.jsonl")) >= episodes


def _timed(args: list[str]) -> float:
    t0 = time.perf_counter()
    run_module(args)
    return time.perf_counter() - t0


def train_and_evaluate(out: Path, task: str, model: str, preset: str, episodes: int,
                       seed: int, extra: list[str]) -> dict:
    """Train (or resume, or reuse) one model on one task, then play its test games."""
    d = out / f"{task}_{model}"
    wall = None
    if not _finished(d, episodes):
        cmd = ["experiments.train", "--task", task, "--model", model, "--preset", preset,
               "--episodes", str(episodes), "--seed", str(seed), "--out", str(d),
               "--no-progress", *extra]
        if (d / "config.json").exists():
            cmd = ["experiments.train", "--resume", "--seed", str(seed), "--episodes",
                   str(episodes), "--out", str(d), "--no-progress"]
        wall = _timed(cmd)
    eval_wall = _timed(["experiments.evaluate", "--run", str(d), "--split", "test"])
    return dict(job=f"{task} {model}", task=task, model=model, run=str(d), train_wall_s=wall,
                eval_wall_s=round(eval_wall, 1))


def random_baseline(out: Path, task: str, seed: int, env_args: list[str]) -> dict:
    """Random actions on the test games of one task (reused if present)."""
    d = out / f"{task}_random"
    wall = None
    if not (d / "eval.jsonl").exists():
        wall = round(_timed(["experiments.evaluate", "--model", "random", "--task", task,
                             "--seed", str(seed), "--out", str(d), *env_args]), 1)
    return dict(job=f"{task} random", task=task, eval_wall_s=wall)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.protocol",
                                 description="3 models x 2 tasks, trained, tested, timed.")
    ap.add_argument("--preset", choices=PRESETS, default="fast")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--models", nargs="+", choices=MODELS, default=list(PAPER_MODELS))
    ap.add_argument("--tasks", nargs="+", choices=TARGETS, default=list(TARGETS))
    ap.add_argument("--hypotheses", default="reference",
                    help="the hypothesis space (reference, or small:MxF for a smoke test)")
    ap.add_argument("--frames", type=int, default=40, help="frames per action")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--out", type=Path, required=True)
    args, extra = ap.parse_known_args(argv)
    runs.check_writable(ap, args.out)
    env_args = ["--hypotheses", args.hypotheses, "--frames", str(args.frames)]
    if args.episodes < 1 or args.jobs < 1:
        ap.error("--episodes and --jobs must be >= 1")
    t0 = time.perf_counter()
    # the training jobs first (the RQN, the slowest, leading), the short random games last
    work = [(train_and_evaluate, (args.out, t, m, args.preset, args.episodes, args.seed,
                                  env_args + extra))
            for m in sorted(args.models, key=lambda m: m != "rqn") for t in args.tasks]
    work += [(random_baseline, (args.out, t, args.seed, env_args)) for t in args.tasks]
    results = run_pool(work, args.jobs, "protocol", progress=not args.no_progress)
    done = sorted((r for r in results if "model" in r),
                  key=lambda r: (args.tasks.index(r["task"]), args.models.index(r["model"])))
    baselines = {r["task"]: r["eval_wall_s"] for r in results if "model" not in r}
    wall = time.perf_counter() - t0
    for r in done:
        a = runs.read_jsonl(Path(r["run"]) / "eval.jsonl")
        b = runs.read_jsonl(args.out / f"{r['task']}_random" / "eval.jsonl")
        r["test_vs_random"] = stats.compare(a, b)
    result = dict(preset=args.preset, episodes=args.episodes, seed=args.seed, jobs=args.jobs,
                  wall_s=round(wall, 1), runs=done, random_eval_wall_s=baselines)
    runs.atomic_write_text(args.out / "protocol.json", json.dumps(result, indent=1))
    print(json.dumps(dict(preset=args.preset, episodes=args.episodes, jobs=args.jobs,
                          wall_s=round(wall, 1),
                          train_wall_s={f"{r['task']}_{r['model']}": r["train_wall_s"]
                                        for r in done})))
    return 0


if __name__ == "__main__":
    sys.exit(main())

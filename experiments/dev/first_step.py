"""How long a user waits for the README's environment example: reset plus the first step, in a
fresh process with an empty cache (cold) and in a second process (warm), for one or more
source trees, alternating between them.

    python -m experiments.dev.first_step [--trees OLD .] [--labels before after] [--repeats 3]
        [--out FILE]

Each run is a new Python process with ``PYTHONPATH`` set to the tree (so ``OLD`` can be a
``git worktree add OLD REV`` of another commit) and ``PHYSIM_COMPILE_CACHE`` set to a fresh
folder: the first process in it is cold, the next one warm. Per tree it prints the medians of
``import``, ``reset``, the first ``step`` and reset plus the first step, cold and warm, as
one JSON line, and the ratio of each tree's medians to the first tree's, keyed by
``--labels`` (default: the trees' paths). Written to ``--out`` (atomically) if given.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, time
t0 = time.perf_counter()
import jax
import numpy as np
from physim.env import PhysimEnv
t1 = time.perf_counter()
env = PhysimEnv("mass", split="test", condition=0)
state = env.reset(jax.random.PRNGKey(0))
jax.block_until_ready(state)
t2 = time.perf_counter()
rng = np.random.default_rng(0)
state = env.step(state, int(rng.integers(env.action_size)))
jax.block_until_ready(state)
t3 = time.perf_counter()
while not state.done:
    state = env.step(state, int(rng.integers(env.action_size)))
print(json.dumps(dict(import_s=t1 - t0, reset_s=t2 - t1, step_s=t3 - t2, first_s=t3 - t1,
                      n_actions=int(state.info["n_actions"]),
                      bits=float(state.info["cum_reward"]))))
"""

KEYS = ("import_s", "reset_s", "step_s", "first_s")


def run_once(tree: Path, cache: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["PYTHONPATH"] = str(tree)
    env["PHYSIM_COMPILE_CACHE"] = str(cache)
    p = subprocess.run([sys.executable, "-c", CHILD], cwd=tree, env=env, capture_output=True,
                       text=True, timeout=1200)
    if p.returncode != 0:
        raise RuntimeError(f"{tree}: {p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trees", nargs="+", default=["."], type=Path)
    ap.add_argument("--labels", nargs="+", help="a name per tree for the output")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    missing = [t for t in args.trees if not (t / "physim" / "__init__.py").exists()]
    if missing:
        ap.error(f"not a physim source tree: {', '.join(map(str, missing))}")
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    if args.labels and len(args.labels) != len(args.trees):
        ap.error("--labels needs one name per tree")
    trees = [t.resolve() for t in args.trees]
    labels = args.labels or [str(t) for t in trees]
    timings: dict = {label: dict(cold=[], warm=[]) for label in labels}
    with tempfile.TemporaryDirectory(prefix="physim-first-step-") as tmp:
        for r in range(args.repeats):
            for i, tree in enumerate(trees):
                cache = Path(tmp) / f"r{r}-t{i}"
                timings[labels[i]]["cold"].append(run_once(tree, cache))
                timings[labels[i]]["warm"].append(run_once(tree, cache))
    out = dict(repeats=args.repeats, command=" ".join(["python -m experiments.dev.first_step",
                                                       *(argv or sys.argv[1:])]), trees={})
    base = None
    for label, rs in timings.items():
        med = {phase: {k: round(statistics.median(x[k] for x in rs[phase]), 3) for k in KEYS}
               for phase in ("cold", "warm")}
        med["result"] = sorted({(x["n_actions"], round(x["bits"], 6))
                                for phase in ("cold", "warm") for x in rs[phase]})
        base = base or med
        med["ratio_to_first_tree"] = {
            phase: round(med[phase]["first_s"] / base[phase]["first_s"], 3)
            for phase in ("cold", "warm")}
        out["trees"][label] = med
    print(json.dumps(out))
    if args.out:
        from experiments import runs as run_files
        run_files.atomic_write_text(args.out, json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()

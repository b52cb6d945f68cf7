"""Compile time and size of the environment's step program, and its run time, as JSON; or the
distinct programs any command compiles.

    python -m experiments.dev.compile_cost [--repeats 7]
    python -m experiments.dev.compile_cost --command experiments.reproduce --quick --out DIR
    python -m experiments.dev.compile_cost --save FILE --top 40 --command MODULE ARGS...

With ``--command MODULE ARGS...`` it runs ``python -m MODULE ARGS...`` with no persistent
cache and ``$PHYSIM_COMPILE_LOG`` set (:func:`physim.compile_cache.log_compiles`), so every
process of the command (reproduce's workers too) logs each XLA compile, and prints one JSON
line: the command's wall time, its compiles, their total seconds, the distinct programs
(by function name) and, per program, how often and how long it compiled, longest first
(``--top N`` of them, default 20); ``--save FILE`` (before ``--command``) also writes it to
FILE, atomically.

Compiling dominates short runs (``reproduce --quick``, the tests): every distinct program
carries the physics. This prints, for ``jit(env.step)`` on the reference space: compile
seconds, lines of the optimised HLO, the memory mappings the program holds (Linux; a
process may hold vm.max_map_count of them, docs/physics.md) and the median step time;
and the first-call and steady rates of a 40-frame rollout of E episodes x 1,024
hypotheses (E = 8, 32). To compare
with an older commit, check it out (``git worktree add OLD REV``) and run this file against
each tree in one command (the file imports physim from PYTHONPATH)::

    PYTHONPATH=OLD python experiments/dev/compile_cost.py; PYTHONPATH=. python experiments/dev/compile_cost.py
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import jax
import jax.numpy as jnp

import physim
from experiments.benchmark import workload
from physim.env import PhysimEnv
from physim.physics.parallel import rollout_sharded


def _median_s(fn, repeats: int) -> float:
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(i))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _memory_maps():
    """The process's memory mappings (Linux: lines of /proc/self/maps), else None."""
    try:
        with open("/proc/self/maps") as f:
            return sum(1 for _ in f)
    except OSError:
        return None


def command_compiles(command: list, top: int = 20) -> dict:
    """Run ``python -m <command>`` with every compile logged (no persistent cache); the
    summary of :func:`main`'s ``--command`` mode."""
    import os
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        log = os.path.join(tmp, "compiles.jsonl")
        env = dict(os.environ, PHYSIM_COMPILE_LOG=log, PHYSIM_COMPILE_CACHE="off")
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", *command], env=env)
        wall = time.perf_counter() - t0
        rows = []
        if os.path.exists(log):
            with open(log) as f:
                rows = [json.loads(line) for line in f if line.strip()]
    per: dict = {}
    for r in rows:
        p = per.setdefault(r["fun_name"], [0, 0.0])
        p[0] += 1
        p[1] += r["seconds"]
    ranked = sorted(per.items(), key=lambda kv: -kv[1][1])
    return dict(command=" ".join(command), returncode=proc.returncode, wall_s=round(wall, 1),
                processes=len({r["pid"] for r in rows}), compiles=len(rows),
                compile_s=round(sum(r["seconds"] for r in rows), 1), programs=len(per),
                longest=[dict(fun_name=k, compiles=n, seconds=round(s, 2))
                         for k, (n, s) in ranked[:top]])


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--command" in argv:
        i = argv.index("--command")
        if i + 1 >= len(argv):
            sys.exit("--command needs a module to run, e.g. --command experiments.reproduce --quick")
        head = argparse.ArgumentParser(prog="python -m experiments.dev.compile_cost")
        head.add_argument("--save", metavar="FILE", help="also write the JSON line to FILE")
        head.add_argument("--top", type=int, default=20, help="programs listed, longest first")
        opts = head.parse_args(argv[:i])
        out = command_compiles(argv[i + 1:], top=opts.top)
        print(json.dumps(out))
        if opts.save:
            from experiments import runs
            runs.atomic_write_text(opts.save, json.dumps(out, indent=1) + "\n")
        return out["returncode"]
    ap = argparse.ArgumentParser(prog="python -m experiments.dev.compile_cost",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    # compile times are measured: no program comes from the persistent cache
    jax.config.update("jax_enable_compilation_cache", False)
    out = {}
    env = PhysimEnv("mass", split="test")
    state = env.reset_to(0)
    maps = _memory_maps()
    t0 = time.perf_counter()
    step = jax.jit(env.step).lower(state, jnp.int32(200)).compile()
    out["step_compile_s"] = time.perf_counter() - t0
    if maps is not None:  # what the program holds of the process's vm.max_map_count
        out["step_memory_maps"] = _memory_maps() - maps
    out["step_hlo_lines"] = len(step.as_text().splitlines())
    jax.block_until_ready(step(state, jnp.int32(200)))
    out["step_ms"] = 1e3 * _median_s(lambda i: step(state, jnp.int32(100 + 50 * i)),
                                     args.repeats)
    cfg = physim.WorldConfig()
    for e in (8, 32):
        flat, _, _ = workload(e)
        fn = jax.jit(lambda *a: rollout_sharded(cfg, *a)[0])
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*flat))
        out[f"rollout_E{e}_first_call_s"] = time.perf_counter() - t0
        rate = flat[1].shape[0] * 40 / _median_s(lambda i: fn(*flat), args.repeats)
        out[f"rollout_E{e}_Msteps_per_s"] = rate / 1e6
    print(json.dumps({k: round(v, 3) for k, v in out.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Compile time and size of the environment's step program, and its run time, as JSON.

    python -m experiments.dev.compile_cost [--repeats 7]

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


def main(argv=None) -> int:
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

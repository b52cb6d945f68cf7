"""Jobs in worker processes that run ``python -m`` modules in-process.

A worker is spawned (jax must not be forked) and lives for the whole pool, so jax is imported
once per worker, and programs a worker compiled stay compiled for its next job. One training
process keeps about one core busy: ``jobs = 2`` uses both cores of a 2-core machine. Each
worker keeps to its own share of the CPUs (``run_pool(pin=True)``): left to share both
cores, two workers' XLA thread pools contend. Two 3-seed 400-episode ``fast`` runs side by
side (RQN on mass, MLP on force; warm compilation cache) took 169 and 195 s pinned one core
each, against 189-195 and 219-230 s unpinned (2026-12-18, 2-core CPU).
"""

from __future__ import annotations

import contextlib
import importlib
import io
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Optional, Sequence

from tqdm import tqdm


def run_module(args: list[str]) -> None:
    """``python -m args`` inside this process: the module's ``main(argv)``, its stdout (the
    one-line summaries) dropped; RuntimeError if it fails."""
    module, argv = args[0], args[1:]
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            rc = importlib.import_module(module).main(argv)
    except SystemExit as e:  # argparse usage errors
        rc = e.code
    if rc not in (0, None):
        raise RuntimeError(f"python -m {' '.join(args)} failed ({rc})")


def worker_cpus(index: int, jobs: int, cpus: Sequence[int]) -> Optional[set[int]]:
    """The CPUs worker ``index`` of ``jobs`` keeps to: an equal share of ``cpus`` (the pool's
    own affinity), or None (no pinning) when there are fewer CPUs than jobs."""
    cpus = sorted(cpus)
    if jobs < 1 or len(cpus) < jobs:
        return None
    share, index = len(cpus) // jobs, index % jobs  # a replaced worker takes a share again
    return set(cpus[index * share:(index + 1) * share])


def _init_worker(compile_cache: Optional[str], counter=None, jobs: int = 0,
                 cpus: Sequence[int] = ()) -> None:
    if counter is not None:  # before jax starts its CPU client: its thread pool fits the share
        with counter.get_lock():
            index = counter.value
            counter.value += 1
        mine = worker_cpus(index, jobs, cpus)
        if mine is not None:
            os.sched_setaffinity(0, mine)
    import jax
    if compile_cache is not None:
        jax.config.update("jax_compilation_cache_dir", compile_cache)
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        # every program into the cache, not only those that took a second or more: a job's
        # set-up (the reset table's eager padding, the vmapped reset, the parameter init)
        # is a few hundred small compiles, about 5 s per job, each of which the next job
        # would otherwise compile again
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def run_pool(work: Sequence[tuple[Callable, tuple]], jobs: int, desc: str,
             progress: bool = True, compile_cache: Optional[str] = None,
             pin: bool = True) -> list[dict]:
    """``fn(*args)`` for every (fn, args) of ``work`` (picklable, module-level fns returning
    dicts with a "job" name), ``jobs`` at a time in the given order; results in completion
    order, with a tqdm bar over the jobs. ``compile_cache``: a folder for JAX's persistent
    compilation cache in the workers (compiled programs shared between them and with later
    pools that use the same folder; None: JAX's own setting). The workers cache every
    program, however quick its compile (unless $JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS
    says otherwise). ``pin``: each worker keeps to its own share of this process's CPUs
    (:func:`worker_cpus`; one core each for two jobs on two cores), so that the workers' XLA
    thread pools do not contend for the same cores (see docs/results/README.md)."""
    done = []
    ctx = multiprocessing.get_context("spawn")
    counter = ctx.Value("i", 0) if pin else None
    cpus = tuple(sorted(os.sched_getaffinity(0)))
    with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_init_worker,
                             initargs=(compile_cache, counter, jobs, cpus)) as pool, tqdm(
            total=len(work), desc=desc, disable=not progress) as bar:
        futures = [pool.submit(fn, *args) for fn, args in work]
        for fut in as_completed(futures):
            r = fut.result()
            done.append(r)
            bar.set_postfix_str(r["job"])
            bar.update()
    return done

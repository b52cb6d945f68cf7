"""Jobs in worker processes that run ``python -m`` modules in-process.

A worker is spawned (jax must not be forked) and lives for the whole pool, so jax is imported
once per worker, and programs a worker compiled stay compiled for its next job. One training
process keeps about one core busy: ``jobs = 2`` uses both cores of a 2-core machine. Each
worker keeps to its own share of the CPUs (``run_pool(pin=True)``): left to share both
cores, two workers' XLA thread pools contend. Two 3-seed 400-episode ``fast`` runs side by
side (RQN on mass, MLP on force; warm compilation cache) took 169 and 195 s pinned one core
each, against 189-195 and 219-230 s unpinned (2-core CPU).
"""

from __future__ import annotations

import contextlib
import importlib
import io
import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Callable, Hashable, Optional, Sequence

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


def next_job(pending: Sequence[int], families: Sequence[Optional[Hashable]],
             busy: set) -> int:
    """Which of the ``pending`` job indices to start next (its position in ``pending``): the
    first whose family (``families[i]``: jobs that compile the same programs, e.g. a model's
    two tasks; None: none shared) has no job running, since such a job would compile beside
    it what it is compiling; the first pending job if every one waits on a running family
    (a free worker runs something rather than idling)."""
    for k, i in enumerate(pending):
        if families[i] is None or families[i] not in busy:
            return k
    return 0


def run_pool(work: Sequence[tuple[Callable, tuple]], jobs: int, desc: str,
             progress: bool = True, compile_cache: Optional[str] = None,
             pin: bool = True,
             families: Optional[Sequence[Optional[Hashable]]] = None) -> list[dict]:
    """``fn(*args)`` for every (fn, args) of ``work`` (picklable, module-level fns returning
    dicts with a "job" name), ``jobs`` at a time in the given order, except that a job whose
    family (``families``, one key per job; None: no families) has a job running waits for a
    later one (:func:`next_job`); results in completion order, with a tqdm bar over the
    jobs. Two jobs of one family side by side would each compile the same program (the
    persistent cache only helps the job that starts after the other has compiled it).
    ``compile_cache``: a folder for JAX's persistent
    compilation cache in the workers (compiled programs shared between them and with later
    pools that use the same folder; None: JAX's own setting). The workers cache every
    program, however quick its compile (unless $JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS
    says otherwise). ``pin``: each worker keeps to its own share of this process's CPUs
    (:func:`worker_cpus`; one core each for two jobs on two cores), so that the workers' XLA
    thread pools do not contend for the same cores (see docs/results/README.md)."""
    families = [None] * len(work) if families is None else list(families)
    if len(families) != len(work):
        raise ValueError(f"{len(families)} families for {len(work)} jobs")
    done = []
    ctx = multiprocessing.get_context("spawn")
    counter = ctx.Value("i", 0) if pin else None
    cpus = tuple(sorted(os.sched_getaffinity(0)))
    with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_init_worker,
                             initargs=(compile_cache, counter, jobs, cpus)) as pool, tqdm(
            total=len(work), desc=desc, disable=not progress) as bar:
        pending, running = list(range(len(work))), {}
        while pending or running:
            while pending and len(running) < jobs:
                busy = {families[i] for i in running.values()}
                i = pending.pop(next_job(pending, families, busy))
                fn, args = work[i]
                running[pool.submit(fn, *args)] = i
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                del running[fut]
                r = fut.result()
                done.append(r)
                bar.set_postfix_str(r["job"])
                bar.update()
    return done

"""Jobs in worker processes that run ``python -m`` modules in-process.

A worker is spawned (jax must not be forked) and lives for the whole pool, so jax is imported
once per worker, and programs a worker compiled stay compiled for its next job. One training
process keeps about one core busy: ``jobs = 2`` uses both cores of a 2-core machine.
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


def _init_worker(compile_cache: Optional[str]) -> None:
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
             progress: bool = True, compile_cache: Optional[str] = None) -> list[dict]:
    """``fn(*args)`` for every (fn, args) of ``work`` (picklable, module-level fns returning
    dicts with a "job" name), ``jobs`` at a time in the given order; results in completion
    order, with a tqdm bar over the jobs. ``compile_cache``: a folder for JAX's persistent
    compilation cache in the workers (compiled programs shared between them and with later
    pools that use the same folder; None: JAX's own setting). The workers cache every
    program, however quick its compile (unless $JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS
    says otherwise)."""
    done = []
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_init_worker,
                             initargs=(compile_cache,)) as pool, tqdm(
            total=len(work), desc=desc, disable=not progress) as bar:
        futures = [pool.submit(fn, *args) for fn, args in work]
        for fut in as_completed(futures):
            r = fut.result()
            done.append(r)
            bar.set_postfix_str(r["job"])
            bar.update()
    return done

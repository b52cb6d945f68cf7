"""Shared fixtures."""

import gc
import os
import shutil
import tempfile
from pathlib import Path

import pytest

import physim._brax  # noqa: F401  (brax, with mujoco's import-time print silenced)

REPO_ROOT = Path(__file__).resolve().parents[1]


def _share_compiled_programs() -> None:
    """One persistent JAX compilation cache for the whole test session: both xdist workers
    and every CLI child process (they inherit the environment) load a program another one
    already compiled instead of compiling it again (most of the suite's time is XLA
    compiling the physics; a cached program is the same executable, so results are
    unchanged). Every program is kept, however fast it compiled, as reproduce's workers
    keep them: the two workers, and the programs that the clearing below drops, share some
    800 small ones (the suite: 559, 582 and 603 s in three runs, against 603 and 611 s with
    only programs of a second or more kept). A fresh folder per session, unless
    JAX_COMPILATION_CACHE_DIR is set; the process that made it removes it when the session
    ends (pytest_sessionfinish)."""
    global _OWN_CACHE
    if "JAX_COMPILATION_CACHE_DIR" in os.environ:
        return
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or f"pid{os.getpid()}"
    folder = Path(tempfile.gettempdir()) / f"physim-test-jax-cache-{run}"
    os.environ["JAX_COMPILATION_CACHE_DIR"] = str(folder)
    _OWN_CACHE = folder
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    import jax

    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs",
                      float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))


_OWN_CACHE = None
_share_compiled_programs()


def pytest_sessionfinish(session, exitstatus):
    """The session's compilation cache (about 50 MB) goes when the session that made it
    ends: the xdist controller's, after its workers have finished."""
    if _OWN_CACHE is not None and not hasattr(session.config, "workerinput"):
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)


# The test modules that take longest, slowest first (seconds per module on one of `make
# test`'s two workers: 173, 138, 102, 101, 101, 100, 84, 77, 68, 63, 58, 53, 51,
# 36, 27; the rest under 10). The order also decides which programs a worker finds
# compiled: with every program cached this order ran the suite in 559 and 582 s, the
# modules re-sorted by that run's times in 615 s.
# Run in this order, and with --no-loadscope-reorder (Makefile), xdist hands each worker
# the next longest module, so both finish together; xdist's own order is by test count.
SLOWEST_FIRST = ("test_belief.py", "test_env.py", "test_observer.py", "test_training_cli.py",
                 "test_render.py", "test_physics_api.py", "test_docs.py", "test_planner.py",
                 "test_physics_fidelity.py", "test_mouse.py", "test_search.py",
                 "test_pruning.py", "test_agents.py", "test_physics_invariants.py",
                 "test_parallel.py")


def pytest_collection_modifyitems(config, items):
    """The modules of SLOWEST_FIRST first, in its order, then the others as collected (a
    stable sort: the tests of a module keep their order)."""
    rank = {name: i for i, name in enumerate(SLOWEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


def _memory_maps():
    """(the process's memory mappings, the most it may hold), or None off Linux."""
    try:
        with open("/proc/self/maps") as f:
            held = f.read().count("\n")
        with open("/proc/sys/vm/max_map_count") as f:
            return held, int(f.read())
    except (OSError, ValueError):
        return None


@pytest.fixture(autouse=True)
def _free_compiled_programs():
    """Every compiled program is dropped (``jax.clear_caches``) after a test that leaves the
    process holding over half the memory mappings it may have.

    XLA's CPU backend maps each program's kernels into memory one by one: an env.step
    program holds about 2,200 of the process's memory mappings, Linux allows 65,530
    (vm.max_map_count), and JAX's caches keep every program alive. The one-process suite,
    which compiles some 2,600 programs, crashed when it ran out of them (a segfault or an
    abort inside XLA's compile or the cache's serialize, always in the same late test).
    Clearing after every module instead cost some 900 extra small compiles under `make
    test`; a program needed again loads from the persistent cache."""
    yield
    maps = _memory_maps()
    if maps is not None and maps[0] > maps[1] // 2:
        import jax

        jax.clear_caches()
        gc.collect()


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """The reference test vectors, ``tests/data/`` (its README says where they come from)."""
    return REPO_ROOT / "tests" / "data"


# Property tests draw the same examples on every run (same seed, same result; no CI flakes).
from hypothesis import settings  # noqa: E402

settings.register_profile("physim", derandomize=True, deadline=None)
settings.load_profile("physim")

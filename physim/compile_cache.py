"""JAX's persistent compilation cache, on by default for every program physim compiles.

Importing physim calls :func:`enable`: compiled programs are kept on disk, so a second
process (a notebook restarted, a script run again, a test worker) loads a program instead of
compiling it again; the executable is the same, so results are unchanged. Every program is
kept, however fast it compiled.

Where the cache lives, in order:

* ``$JAX_COMPILATION_CACHE_DIR``, if set (JAX's own variable; physim leaves it to JAX);
* ``$PHYSIM_COMPILE_CACHE``: a folder, or ``off`` (also ``0``, ``false``, ``no``) for no cache;
* ``$XDG_CACHE_HOME/physim/jax``, else ``~/.cache/physim/jax``.

A folder set with ``jax.config.update("jax_compilation_cache_dir", ...)`` before physim is
imported is kept as it is.

``$PHYSIM_COMPILE_LOG`` (a file path), if set, makes every process that imports physim
append one JSON line per XLA compile (or persistent-cache load) to that file: ``{"pid", "fun_name", "seconds"}``
(:func:`log_compiles`). ``python -m experiments.dev.compile_cost --command ...`` sets it to
count the distinct programs a command compiles, its worker processes included.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Optional

import jax

OFF = ("off", "0", "false", "no")


def cache_dir(environ=None) -> Optional[Path]:
    """The folder physim's default cache uses for the environment ``environ`` (default
    ``os.environ``), or None where it is off or left to JAX's own variable."""
    env = os.environ if environ is None else environ
    if env.get("JAX_COMPILATION_CACHE_DIR"):
        return None
    setting = env.get("PHYSIM_COMPILE_CACHE")
    if setting is not None:
        return None if setting.strip().lower() in OFF + ("",) else Path(setting).expanduser()
    base = env.get("XDG_CACHE_HOME") or str(Path("~/.cache").expanduser())
    return Path(base) / "physim" / "jax"


_LOGGING = []


def log_compiles(path) -> None:
    """Append a JSON line ``{"pid", "fun_name", "seconds"}`` to ``path`` for every backend
    compile in this process from now on (JAX's backend-compile event, which also covers a
    program loaded from the persistent cache: turn the cache off to count compiles).
    Idempotent per path."""
    from jax._src import dispatch, monitoring

    path = str(path)
    if path in _LOGGING:
        return
    _LOGGING.append(path)

    def listener(event, duration, **kwargs):
        if event != dispatch.BACKEND_COMPILE_EVENT:
            return
        with open(path, "a") as f:
            f.write(json.dumps(dict(pid=os.getpid(), fun_name=str(kwargs.get("fun_name", "")),
                                    seconds=round(float(duration), 4))) + "\n")

    monitoring.register_event_duration_secs_listener(listener)


def enable(environ=None) -> Optional[Path]:
    """Turn the persistent cache on at :func:`cache_dir` (unless a folder is already set in
    ``jax.config``), keeping every program; returns the folder in use, or None."""
    env = os.environ if environ is None else environ
    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    if env.get("JAX_COMPILATION_CACHE_DIR"):
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        return Path(env["JAX_COMPILATION_CACHE_DIR"])
    folder = cache_dir(env)
    if folder is None:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder

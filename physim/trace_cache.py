"""Traced programs kept on disk, so that a second process skips tracing them.

JAX's persistent compilation cache (:mod:`physim.compile_cache`) saves the compile, but a
process still traces and lowers a program before it can look it up: for the observer's
physics program that is over a second and a half of Python, most of a warm ``env.reset``.
:func:`call` keeps such a program as a ``jax.export`` module (StableHLO) the first time a
process runs it eagerly, and later processes deserialize it instead of tracing. The module
is what tracing gives, so its outputs are the same bit for bit (``tests/test_trace_cache.py``);
its compile is kept by the compilation cache like any other.

Where: a folder ``exported`` inside the compilation cache's folder (``jax_compilation_cache_dir``),
so it moves and turns off with it (``PHYSIM_COMPILE_CACHE=DIR|off``). One file per program
and argument shapes, named by a digest of: the program's name and static settings, the
argument tree, shapes and dtypes, the jax and jaxlib versions, the backend, the dtype flags,
and the text of every physim source file (editing physim makes new entries; delete the folder
to reclaim the space). Only eager calls use it: inside ``jit``, ``vmap`` or ``grad`` the
program is traced into the caller's as usual.
"""

from __future__ import annotations

import functools
import hashlib
import pickle
from pathlib import Path
from typing import Callable, Optional

import jax
import jaxlib
import numpy as np

from physim.atomic_files import atomic_write_bytes

_PACKAGE = Path(__file__).resolve().parent
FOLDER_NAME = "exported"

# programs loaded or exported in this process: {(name, statics, tree, avals): (jitted, out tree)}
_LOADED: dict = {}


def folder() -> Optional[Path]:
    """The folder of exported programs, or None where the compilation cache is off or not a
    local folder."""
    current = jax.config.jax_compilation_cache_dir
    if not current or "://" in str(current):
        return None
    return Path(current) / FOLDER_NAME


@functools.lru_cache(maxsize=None)
def source_digest() -> str:
    """sha256 of physim's source files (their paths and text), read once per process."""
    h = hashlib.sha256()
    for p in sorted(_PACKAGE.rglob("*.py")):
        h.update(str(p.relative_to(_PACKAGE)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _on_one_device(leaves) -> bool:
    """Whether every leaf is a concrete array and all of them are on one device."""
    if not all(isinstance(x, jax.Array) and not isinstance(x, jax.core.Tracer)
               for x in leaves):
        return False
    return len({d for x in leaves for d in x.sharding.device_set}) == 1


def _file_key(name: str, statics, in_tree, avals) -> str:
    parts = (name, repr(statics), str(in_tree), avals, jax.__version__, jaxlib.__version__,
             jax.default_backend(), jax.config.jax_enable_x64,
             jax.config.jax_numpy_dtype_promotion, source_digest())
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:32]


def _named(fn: Callable, name: str) -> Callable:
    fn.__name__ = fn.__qualname__ = name  # the compile log and the HLO module keep the name
    return fn


def _load(path: Path, name: str):
    """(jitted call, out tree) from ``path``, or None if it is missing or unreadable."""
    try:
        blob = pickle.loads(path.read_bytes())
        exported = jax.export.deserialize(bytearray(blob["exported"]))
        return jax.jit(_named(lambda *a: exported.call(*a), name)), blob["out_tree"]
    except Exception:  # noqa: BLE001 -- missing, cut short, or written by another version
        return None


def _export(path: Path, name: str, fn: Callable, in_tree, leaves):
    out_tree = []

    def flat(*xs):
        out = fn(*jax.tree_util.tree_unflatten(in_tree, xs))
        out_leaves, tree = jax.tree_util.tree_flatten(out)
        out_tree.append(tree)
        return tuple(out_leaves)

    exported = jax.export.export(jax.jit(_named(flat, name)))(*leaves)
    try:
        atomic_write_bytes(path, pickle.dumps(dict(exported=bytes(exported.serialize()),
                                              out_tree=out_tree[0])))
    except OSError:
        pass  # a read-only cache: this process still uses the program it traced
    return jax.jit(_named(lambda *a: exported.call(*a), name)), out_tree[0]


def call(name: str, fn: Callable, args: tuple, statics=()):
    """``fn(*args)``, with the traced program kept on disk when the call is eager.

    name: a stable name for ``fn`` (the file key and the compile log's ``fun_name``).
    fn: a function of ``args`` alone (static settings already bound, and listed in
      ``statics``, whose ``repr`` joins the key). args: a tuple of pytrees of jax arrays.
    Where any leaf is a tracer or the leaves span several devices, or the cache is off, this
    is ``fn(*args)``. The outputs are committed to a device where an input is, as a jitted
    function's are.
    """
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    where = folder()
    if where is None or not _on_one_device(leaves):
        return fn(*args)
    avals = tuple(str(jax.typeof(x)) for x in leaves)
    memo = (name, statics, in_tree, avals)
    program = _LOADED.get(memo)
    if program is None:
        path = where / f"{name}-{_file_key(name, statics, in_tree, avals)}.jaxexport"
        program = _load(path, name) if path.exists() else None
        if program is None:
            program = _export(path, name, fn, in_tree, leaves)
        _LOADED[memo] = program
    run, out_tree = program
    outs = run(*leaves)
    if not any(x.committed for x in leaves):
        # an exported program's outputs are committed to their device, where a jitted one's
        # are not when its inputs are not: hand them back uncommitted (a copy through the
        # host), so that feeding them back in (the next step's world) finds the programs
        # already compiled for uncommitted inputs
        outs = [jax.device_put(np.asarray(x)) for x in outs]
    return jax.tree_util.tree_unflatten(out_tree, outs)

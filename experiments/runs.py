"""Run directories on disk: the metrics log, orbax checkpoints, and atomic files (the writers
of :mod:`physim.atomic_files`, re-exported here for the commands).

A run directory holds ``config.json`` (the TrainConfig), ``metrics.jsonl`` (one line per
training episode, appended after every chunk, then fsynced) and ``checkpoint/`` (orbax, the
whole training carry, after every chunk, the last two kept). Metrics are written *before* the
checkpoint of the same chunk, so after a crash the log holds at least the checkpoint's
episodes; ``--resume`` cuts it back to exactly those and goes on from the checkpoint.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import tempfile
from pathlib import Path
from typing import Iterable, Optional

import jax
import orbax.checkpoint as ocp

from physim.atomic_files import atomic_write, atomic_write_text  # noqa: F401 (re-exported)


def check_writable(ap, *dirs, flag: str = "--out") -> None:
    """Exit with code 2 and one ``prog: error:`` line unless every directory in ``dirs`` (None
    skipped) exists and takes new files, or can be created. Called on a CLI's arguments before
    any work, so an unwritable output path fails at once and leaves nothing behind: the probe
    is a temporary directory in the nearest existing ancestor, removed again."""
    for d in dirs:
        if d is None:
            continue
        d = Path(d)
        base = d
        while not base.exists() and base != base.parent:
            base = base.parent
        try:
            if not base.is_dir():
                raise NotADirectoryError(20, "not a directory", str(base))
            os.rmdir(tempfile.mkdtemp(prefix=".physim-probe-", dir=base))
        except OSError as e:
            where = "" if base == d else f" (in {base})"
            ap.exit(2, f"{ap.prog}: error: {flag} {d}: cannot write there{where}: "
                       f"{e.strerror or e}\n")


def json_safe(x):
    """NaN / inf -> None (JSON has no NaN)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def jsonl_text(rows: Iterable[dict]) -> str:
    return "".join(json.dumps({k: json_safe(v) for k, v in r.items()}) + "\n" for r in rows)


def append_jsonl(path: Path, rows: list[dict]) -> None:
    """Append rows and fsync (the log grows while a run goes on)."""
    if not rows:
        return
    with open(path, "a") as f:
        f.write(jsonl_text(rows))
        f.flush()
        os.fsync(f.fileno())


def read_jsonl(path: Path) -> list[dict]:
    path = Path(path)
    if not path.exists():
        return []
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def checkpoint_manager(run_dir: Path) -> ocp.CheckpointManager:
    return ocp.CheckpointManager(
        Path(run_dir).absolute() / "checkpoint",
        options=ocp.CheckpointManagerOptions(max_to_keep=2, create=True))


def latest_step(run_dir: Path) -> Optional[int]:
    """The step of the latest checkpoint in ``run_dir``, None if it holds none. It only reads
    (unlike :func:`checkpoint_manager`, it creates no folder), and it builds no environment,
    so a run without a checkpoint is refused before anything is computed."""
    folder = Path(run_dir).absolute() / "checkpoint"
    if not folder.is_dir():
        return None
    absl = logging.getLogger("absl")  # orbax warns that a read-only manager will not save
    level = absl.level
    absl.setLevel(logging.ERROR)
    try:
        with contextlib.closing(ocp.CheckpointManager(folder, options=ocp.CheckpointManagerOptions(
                create=False, read_only=True))) as mngr:
            return mngr.latest_step()
    finally:
        absl.setLevel(level)


def save_checkpoint(mngr: ocp.CheckpointManager, step: int, carry) -> None:
    mngr.save(step, args=ocp.args.StandardSave(carry))
    mngr.wait_until_finished()


def restore_checkpoint(mngr: ocp.CheckpointManager, template):
    """The latest checkpoint restored into the structure of ``template`` (None if none)."""
    step = mngr.latest_step()
    if step is None:
        return None
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, template)
    return mngr.restore(step, args=ocp.args.StandardRestore(abstract))

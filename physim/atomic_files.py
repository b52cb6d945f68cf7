"""Files written atomically: into a new temporary file beside the target, then renamed onto it,
so a reader (or a run resumed after a crash) never sees half a file and an older file stays
whole until the new one is complete. Every writer in physim, agents and experiments uses these.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import Callable


def _new_temp(path: Path) -> str:
    """An empty, new file beside ``path``, created with mode 0o666 less the umask (as
    ``open`` would; tempfile.mkstemp makes 0o600, which leaves files readable by the owner
    only)."""
    while True:
        tmp = str(path.parent / f"{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp


def atomic_write(path, write: Callable[[str], None]) -> None:
    """Call ``write(tmp_path)`` then rename onto ``path`` (its folder made if missing); the
    temporary file is removed if ``write`` raises."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _new_temp(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_text(path, text: str) -> None:
    """``text`` as the whole of ``path``."""
    def write(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    atomic_write(path, write)


def atomic_write_bytes(path, data: bytes) -> None:
    """``data`` as the whole of ``path``."""
    def write(tmp):
        with open(tmp, "wb") as f:
            f.write(data)
    atomic_write(path, write)

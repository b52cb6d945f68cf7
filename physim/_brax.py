"""brax, imported with mujoco's import-time noise kept out of our commands' output.

``import brax.envs`` pulls in ``mujoco.mjx``, whose ``mujoco.mjx.warp`` prints "Failed to
import warp: ..." and "Failed to import mujoco_warp: ..." to stdout when the optional NVIDIA
Warp package is absent (physim never uses it). Everything in the project that needs brax
imports it from here, so that the print is silenced in this one place; any other line the
import prints still goes through.
"""

from __future__ import annotations

import contextlib
import io
import sys

_NOISE = ("Failed to import warp:", "Failed to import mujoco_warp:")


def _quiet_import():
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            import mujoco.mjx.warp  # noqa: F401  (the module that prints)
    except ImportError:
        pass  # no mujoco: brax imports without it
    finally:
        kept = [line for line in buf.getvalue().splitlines(keepends=True)
                if not line.startswith(_NOISE)]
        sys.stdout.write("".join(kept))


_quiet_import()

import brax  # noqa: E402
import brax.envs  # noqa: E402
from brax.envs.base import Env, State  # noqa: E402

__all__ = ["brax", "Env", "State"]

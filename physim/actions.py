"""The 645 discrete cursor actions (docs/spec.md, section 3) and Robert Penner's easing functions.

An action ``a`` in 0..644 splits into ``obj = a % 5`` (0 = no puck, 1..4 = that puck) and
``kind = a // 5`` in 0..128:

* kind 0: stay; kinds 1, 2: up (+y) / down (-y) 1 m; kinds 3, 4: right (+x) / left (-x) 1 m;
* kinds 5..128: easing ``e = (kind - 5) // 4`` (index into :data:`EASING_NAMES`) and
  quadrant ``q = (kind - 5) % 4`` with signs q0 (+x, +y), q1 (-x, -y), q2 (+x, -y),
  q3 (-x, +y); the offset at progress p is ``(sx * p, sy * f_e(p))`` (1 m each way at p = 1).

Over an action of T frames, frame t (0..T-1) uses ``p = (t + 1) / T`` (so the last frame is at
the target; the reference used t / T). Points are ``start cursor + offset``, each clipped to
x in [0.25, 5.75], y in [0.25, 3.75].

The decoder is jittable and vmappable over ``action`` and ``cursor``; it has no Python branch
on the traced action. Out-of-range traced actions are not checked (``kind`` is clipped to
0..128); call :func:`validate_action` on host-side ints first.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

N_OBJECTS = 5  # none + 4 pucks
N_KINDS = 129  # stay, 4 straight moves, 31 easings x 4 quadrants
N_ACTIONS = N_OBJECTS * N_KINDS  # 645
N_STRAIGHT = 5  # kinds 0..4
N_QUADRANTS = 4
DEFAULT_FRAMES = 40

CURSOR_LOW = (0.25, 0.25)  # (x, y) m
CURSOR_HIGH = (5.75, 3.75)

STRAIGHT_NAMES = ("stay", "up", "down", "right", "left")
STRAIGHT_DIRECTIONS = ((0.0, 0.0), (0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0))
QUADRANT_SIGNS = ((1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0))  # (sx, sy) of q = 0..3


# --- Penner easings: raw formulas (easings.net forms), f: p in [0, 1] -> float --------------
# Each takes a float32 array p and is evaluated elementwise; _pin() fixes the endpoints.

_BACK_C1 = 1.70158
_BACK_C2 = _BACK_C1 * 1.525
_BACK_C3 = _BACK_C1 + 1.0
_ELASTIC_C4 = 2.0 * math.pi / 3.0
_ELASTIC_C5 = 2.0 * math.pi / 4.5
_BOUNCE_N1 = 7.5625
_BOUNCE_D1 = 2.75


def _power_in(n):
    return lambda p: p**n


def _power_out(n):
    return lambda p: 1.0 - (1.0 - p) ** n


def _power_in_out(n):
    return lambda p: jnp.where(p < 0.5, 2.0 ** (n - 1) * p**n, 1.0 - (2.0 - 2.0 * p) ** n / 2.0)


def _sqrt0(x):
    return jnp.sqrt(jnp.maximum(x, 0.0))


def _bounce_out(p):
    n1, d1 = _BOUNCE_N1, _BOUNCE_D1
    return jnp.where(
        p < 1.0 / d1,
        n1 * p * p,
        jnp.where(
            p < 2.0 / d1,
            n1 * (p - 1.5 / d1) ** 2 + 0.75,
            jnp.where(p < 2.5 / d1, n1 * (p - 2.25 / d1) ** 2 + 0.9375, n1 * (p - 2.625 / d1) ** 2 + 0.984375),
        ),
    )


_RAW_EASINGS = (
    ("linear", lambda p: p),
    ("quad-in", _power_in(2)),
    ("quad-out", _power_out(2)),
    ("quad-in-out", _power_in_out(2)),
    ("cubic-in", _power_in(3)),
    ("cubic-out", _power_out(3)),
    ("cubic-in-out", _power_in_out(3)),
    ("quart-in", _power_in(4)),
    ("quart-out", _power_out(4)),
    ("quart-in-out", _power_in_out(4)),
    ("quint-in", _power_in(5)),
    ("quint-out", _power_out(5)),
    ("quint-in-out", _power_in_out(5)),
    ("sine-in", lambda p: 1.0 - jnp.cos(p * (math.pi / 2.0))),
    ("sine-out", lambda p: jnp.sin(p * (math.pi / 2.0))),
    ("sine-in-out", lambda p: (1.0 - jnp.cos(math.pi * p)) / 2.0),
    ("circ-in", lambda p: 1.0 - _sqrt0(1.0 - p * p)),
    ("circ-out", lambda p: _sqrt0(1.0 - (p - 1.0) ** 2)),
    (
        "circ-in-out",
        lambda p: jnp.where(
            p < 0.5, (1.0 - _sqrt0(1.0 - (2.0 * p) ** 2)) / 2.0, (_sqrt0(1.0 - (2.0 - 2.0 * p) ** 2) + 1.0) / 2.0
        ),
    ),
    ("expo-in", lambda p: 2.0 ** (10.0 * p - 10.0)),
    ("expo-out", lambda p: 1.0 - 2.0 ** (-10.0 * p)),
    (
        "expo-in-out",
        lambda p: jnp.where(p < 0.5, 2.0 ** (20.0 * p - 10.0) / 2.0, (2.0 - 2.0 ** (10.0 - 20.0 * p)) / 2.0),
    ),
    ("elastic-in", lambda p: -(2.0 ** (10.0 * p - 10.0)) * jnp.sin((10.0 * p - 10.75) * _ELASTIC_C4)),
    ("elastic-out", lambda p: 2.0 ** (-10.0 * p) * jnp.sin((10.0 * p - 0.75) * _ELASTIC_C4) + 1.0),
    (
        "elastic-in-out",
        lambda p: jnp.where(
            p < 0.5,
            -(2.0 ** (20.0 * p - 10.0) * jnp.sin((20.0 * p - 11.125) * _ELASTIC_C5)) / 2.0,
            2.0 ** (10.0 - 20.0 * p) * jnp.sin((20.0 * p - 11.125) * _ELASTIC_C5) / 2.0 + 1.0,
        ),
    ),
    ("back-in", lambda p: _BACK_C3 * p**3 - _BACK_C1 * p**2),
    ("back-out", lambda p: 1.0 + _BACK_C3 * (p - 1.0) ** 3 + _BACK_C1 * (p - 1.0) ** 2),
    (
        "back-in-out",
        lambda p: jnp.where(
            p < 0.5,
            (2.0 * p) ** 2 * ((_BACK_C2 + 1.0) * 2.0 * p - _BACK_C2) / 2.0,
            ((2.0 * p - 2.0) ** 2 * ((_BACK_C2 + 1.0) * (2.0 * p - 2.0) + _BACK_C2) + 2.0) / 2.0,
        ),
    ),
    ("bounce-in", lambda p: 1.0 - _bounce_out(1.0 - p)),
    ("bounce-out", _bounce_out),
    (
        "bounce-in-out",
        lambda p: jnp.where(p < 0.5, (1.0 - _bounce_out(1.0 - 2.0 * p)) / 2.0, (1.0 + _bounce_out(2.0 * p - 1.0)) / 2.0),
    ),
)

EASING_NAMES: tuple[str, ...] = tuple(name for name, _ in _RAW_EASINGS)
N_EASINGS = len(EASING_NAMES)  # 31
assert N_OBJECTS * (N_STRAIGHT + N_EASINGS * N_QUADRANTS) == N_ACTIONS == 645


def _pin(raw):
    """Wrap a raw easing so that p <= 0 gives exactly 0 and p >= 1 exactly 1 (float32)."""

    def f(p):
        p = jnp.asarray(p, jnp.float32)
        inner = jnp.clip(p, 0.0, 1.0)
        value = jnp.asarray(raw(inner), jnp.float32)
        return jnp.where(p <= 0.0, 0.0, jnp.where(p >= 1.0, 1.0, value)).astype(jnp.float32)

    return f


EASINGS = tuple(_pin(raw) for _, raw in _RAW_EASINGS)
"""The 31 easings as jnp functions float32 [...] -> float32 [...], aligned with EASING_NAMES.

Inputs are clamped to [0, 1]; f(0) = 0 and f(1) = 1 exactly. elastic and back overshoot."""


def ease_all(p) -> jnp.ndarray:
    """All 31 easings at p: float [...] -> float32 [31, ...]."""
    return jnp.stack([f(p) for f in EASINGS])


def ease(e, p) -> jnp.ndarray:
    """Easing number e (int, may be traced; clipped to 0..30) at p: float [...] -> float32 [...]."""
    return ease_all(p)[jnp.clip(jnp.asarray(e, jnp.int32), 0, N_EASINGS - 1)]


# --- action decoding -------------------------------------------------------------------------


def progress(n_frames: int = DEFAULT_FRAMES) -> jnp.ndarray:
    """float32 [T]: p = (t + 1) / T for t = 0..T-1 (last entry exactly 1)."""
    return jnp.arange(1, n_frames + 1, dtype=jnp.float32) / jnp.float32(n_frames)


def action_object(action) -> jnp.ndarray:
    """int32 []: controlled puck, 0 = none, 1..4."""
    return jnp.asarray(action, jnp.int32) % N_OBJECTS


def action_offsets(action, p) -> jnp.ndarray:
    """Unclipped cursor offset of ``action`` at progress values p: float [T] -> float32 [T, 2]."""
    p = jnp.asarray(p, jnp.float32)
    kind = jnp.clip(jnp.asarray(action, jnp.int32) // N_OBJECTS, 0, N_KINDS - 1)
    direction = jnp.asarray(STRAIGHT_DIRECTIONS, jnp.float32)[jnp.minimum(kind, N_STRAIGHT - 1)]  # [2]
    straight = p[:, None] * direction  # [T, 2]
    eased_kind = jnp.maximum(kind - N_STRAIGHT, 0)
    e = eased_kind // N_QUADRANTS
    signs = jnp.asarray(QUADRANT_SIGNS, jnp.float32)[eased_kind % N_QUADRANTS]  # [2]
    eased = jnp.stack([p, ease(e, p)], axis=-1) * signs  # [T, 2]
    return jnp.where(kind < N_STRAIGHT, straight, eased)


def clip_cursor(point) -> jnp.ndarray:
    """Clip cursor points [..., 2] into x in [0.25, 5.75], y in [0.25, 3.75]."""
    low = jnp.asarray(CURSOR_LOW, jnp.float32)
    high = jnp.asarray(CURSOR_HIGH, jnp.float32)
    return jnp.clip(jnp.asarray(point, jnp.float32), low, high)


def action_path(action, cursor, p) -> jnp.ndarray:
    """Cursor points of ``action`` from start ``cursor`` [2] at progress p [T] -> float32 [T, 2]."""
    return clip_cursor(jnp.asarray(cursor, jnp.float32) + action_offsets(action, p))


def decode_action(action, cursor, n_frames: int = DEFAULT_FRAMES) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(obj int32 [], path float32 [T, 2]) of ``action`` started at ``cursor`` [2].

    ``path[t]`` is the cursor at frame t, with p = (t + 1) / T; ``path[-1]`` is the clipped
    target. The next action starts at ``path[-1]``. ``n_frames`` must be static under jit.
    """
    return action_object(action), action_path(action, cursor, progress(n_frames))


# --- host-side helpers -----------------------------------------------------------------------


def validate_action(a) -> int:
    """Host-side check: a Python / numpy int in 0..644, returned as int; TypeError / ValueError."""
    if isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.integer)):
        raise TypeError(f"action must be an int, got {type(a).__name__}")
    if not 0 <= a < N_ACTIONS:
        raise ValueError(f"action {a} out of range 0..{N_ACTIONS - 1}")
    return int(a)


def encode_action(kind: int, obj: int) -> int:
    """Inverse of the split: a = kind * 5 + obj, for kind in 0..128 and obj in 0..4."""
    if not 0 <= kind < N_KINDS or not 0 <= obj < N_OBJECTS:
        raise ValueError(f"kind must be in 0..{N_KINDS - 1} and obj in 0..{N_OBJECTS - 1}, got {kind}, {obj}")
    return kind * N_OBJECTS + obj


def eased_kind(easing: str, quadrant: int) -> int:
    """kind = 5 + 4 * e + q for easing name (e.g. "bounce-out") and quadrant q in 0..3."""
    if easing not in EASING_NAMES:
        raise ValueError(f"unknown easing {easing!r}; expected one of {EASING_NAMES}")
    if not 0 <= quadrant < N_QUADRANTS:
        raise ValueError(f"quadrant must be in 0..3, got {quadrant}")
    return N_STRAIGHT + N_QUADRANTS * EASING_NAMES.index(easing) + quadrant


def action_name(a) -> str:
    """Readable name, e.g. "bounce-out, quadrant 2, puck 3", "stay, no puck", "up, puck 1".

    The quadrant number is the spec's q: 0 (+x, +y), 1 (-x, -y), 2 (+x, -y), 3 (-x, +y).
    """
    a = validate_action(a)
    obj, kind = a % N_OBJECTS, a // N_OBJECTS
    puck = "no puck" if obj == 0 else f"puck {obj}"
    if kind < N_STRAIGHT:
        return f"{STRAIGHT_NAMES[kind]}, {puck}"
    e, q = divmod(kind - N_STRAIGHT, N_QUADRANTS)
    return f"{EASING_NAMES[e]}, quadrant {q}, {puck}"

"""Strategies as measurements: every control period of a game, labelled with a coder's code.

Bramley et al. (2018) had coders label every control period (one grab to its release) of
their Exp 2 by hand. This module labels the periods of any :class:`physim.gamelog.GameLog`
(agents' games, browser games, imported recordings) by measurable quantities, so that the
same classifier counts strategies for every player. It is pure numpy, batched over games:
:func:`stack_logs` pads G games into [G, T] arrays, and :func:`classify` lays their valid
frames end to end and computes every quantity as a vectorised reduction over them, with no
Python loop over games or periods (1,000 games in about a second on two cores:
``python -m experiments.strategies --run DIR --benchmark``).

**Periods.** ``ctl[t] = held[t - 1]`` (``ctl[0] = 0``) is the puck whose control produced
state t. A period is a maximal run of frames a..b with ``ctl == k > 0``: the puck is grabbed
at state ``a - 1`` (the grab state) and the state after its last controlled step is ``b``
(the release state). It is *released* when ``held[b] != k`` (a log that ends while holding
never releases). Frames with ``ctl == 0`` are *watching*.

**Targets.** World ``"paper"`` (physim's tasks, where all four pucks matter): every puck is a
target, and the targets of a held puck k are the other three. World ``"bramley2018"`` (the
two-target design): pucks 1 and 2 (A and B) are the targets, 3 and 4 distractors; the
targets of k are A and B other than k. Any other world is a ValueError.

**Predicates**, in :data:`PREDICATES` order; thresholds are fields of
:class:`StrategyConfig` (``gap`` is centre distance minus 2 radii; *contact* is
``gap < contact_gap``):

* deconfounding: k is not a target and its distance to every target grows by at least
  ``deconfound_gain`` m from the grab state to the release state;
* encroaching: k is a target and, for some other target j, the gap k-j is at least
  ``encroach_gap`` at the grab state and falls below it during the period, and k touches no
  target during the period (a target brought within d of the other's edge, with no contact);
* launching: k is released faster than ``throw_speed`` m/s and touches a target of k within
  ``follow_s`` s of the release (before k is grabbed again);
* knocking: k touches a target of k in a state of the period (while held);
* throwing: k is a target, touches no puck during the period, is released faster than
  ``throw_speed`` and flies ``follow_s`` s without touching any puck (the whole window
  observed: not grabbed again, not cut by the game's end): thrown "while avoiding
  collisions";
* shaking: k's velocity reverses at least ``shake_reversals`` times within some
  ``shake_window_s`` s of the period; a reversal is a frame where k moves faster than
  ``shake_speed`` m/s in a direction more than 90 degrees from its last such frame of the
  period, with no contact of k (with a puck or a wall) in between (a bounce is not a shake);
* controlling: k moves faster than ``control_speed`` m/s at the grab state and is released
  (or the log ends) at less than ``control_fraction`` x that speed and not faster than
  ``throw_speed`` (stopping or slowing it, not throwing it).

**Labels** (:data:`CODES`, the coders' codes and letters). Each period gets two:

* ``label`` (strict): its one true predicate; ``multiple`` where two or more hold;
  ``unclear`` where none does;
* ``primary``: the first true predicate in the coders' own listing order (:data:`PREDICATES`:
  d, e, l, k, t, s, c, as the coding scheme lists them); ``unclear`` where none holds. It
  names one strategy for a period that does several, as the coders mostly did (their
  ``multiple`` is 0-4% of periods).

Frames are labelled by the primary label of the period they belong to, and the frames after a
release, up to ``follow_s`` s and before the next control, belong to the released period
(its follow-through); the rest are watching (:data:`WATCHING`).

Time: frames are ``dt`` = 1/60 s apart (physim's frame; the Bramley recordings' rows are
physics steps of 1/60 s too), so windows in seconds are counted in frames.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple, Sequence

import numpy as np

from physim.gamelog import N_PUCKS, GameLog

CODES = ("deconfounding", "encroaching", "launching", "knocking", "throwing", "shaking",
         "controlling", "multiple", "unclear")
"""Period labels, the coders' codes (their letters: :data:`LETTERS`)."""
LETTERS = ("d", "e", "l", "k", "t", "s", "c", "m", "u")
PREDICATES = CODES[:7]
"""The measurable strategies; a period's ``flags`` [P, 7] are in this order."""
MULTIPLE, UNCLEAR = CODES.index("multiple"), CODES.index("unclear")
WATCHING = len(CODES)
"""Frame label of frames that belong to no period (nothing controlled, no follow-through)."""
FRAME_NAMES = CODES + ("watching",)
PAD = -1
"""Frame label of padding frames (beyond a game's end)."""
WORLD_TARGETS = {"paper": (True, True, True, True), "bramley2018": (True, True, False, False)}
"""Which pucks are targets, per world preset."""


@dataclasses.dataclass(frozen=True)
class StrategyConfig:
    """The classifier's thresholds (module docstring; lengths m, speeds m/s, times s).

    The defaults are chosen from the distributions of the quantities over all players' games,
    by the rules in docs/strategies.md.
    """

    radius: float = 0.25
    dt: float = 1.0 / 60.0
    interior: tuple = (0.2, 5.8, 0.2, 3.8)
    contact_gap: float = 0.01
    encroach_gap: float = 0.25
    throw_speed: float = 1.0
    follow_s: float = 1.0
    shake_reversals: int = 2
    shake_window_s: float = 1.0
    shake_speed: float = 0.5
    control_speed: float = 1.0
    control_fraction: float = 0.5
    deconfound_gain: float = 0.25

    def __post_init__(self):
        for name in ("radius", "dt", "contact_gap", "encroach_gap", "throw_speed", "follow_s",
                     "shake_window_s", "shake_speed", "control_speed", "deconfound_gain"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"StrategyConfig.{name} must be a finite number > 0, got {v!r}")
        if not 0 < self.control_fraction < 1:
            raise ValueError(f"StrategyConfig.control_fraction must lie in (0, 1), got "
                             f"{self.control_fraction!r}")
        if not (isinstance(self.shake_reversals, (int, np.integer)) and self.shake_reversals >= 1):
            raise ValueError(f"StrategyConfig.shake_reversals must be an int >= 1, got "
                             f"{self.shake_reversals!r}")
        if self.encroach_gap <= self.contact_gap:
            raise ValueError("StrategyConfig.encroach_gap must exceed contact_gap")

    def frames(self, seconds: float) -> int:
        """A time in s as a whole number of frames (at least 1)."""
        return max(1, int(round(seconds / self.dt)))


class Stacked(NamedTuple):
    """G games padded to T frames (the longest). pos, vel float32 [G, T, 4, 2] (padding: the
    last frame repeated, velocity 0); held int8 [G, T] (padding 0); valid bool [G, T];
    n_frames int [G]; targets bool [G, 4] (the world's target pucks)."""

    pos: np.ndarray
    vel: np.ndarray
    held: np.ndarray
    valid: np.ndarray
    n_frames: np.ndarray
    targets: np.ndarray


def world_targets(world: str) -> tuple:
    """The target pucks of a world preset (bool x 4); ValueError for an unknown world."""
    if world not in WORLD_TARGETS:
        raise ValueError(f"unknown world {world!r}: the classifier knows {sorted(WORLD_TARGETS)}")
    return WORLD_TARGETS[world]


def stack_logs(logs: Sequence[GameLog]) -> Stacked:
    """Pad G game logs into :class:`Stacked` arrays [G, T_max] (ValueError if empty or not
    GameLogs, or a world is unknown)."""
    logs = list(logs)
    if not logs:
        raise ValueError("stack_logs: no games")
    bad = [type(g).__name__ for g in logs if not isinstance(g, GameLog)]
    if bad:
        raise ValueError(f"stack_logs: expected GameLogs, got {bad[0]}")
    n = np.array([g.n_frames for g in logs], np.int64)
    g_count, t_max = len(logs), int(n.max())
    pos = np.concatenate([g.pos for g in logs])
    vel = np.concatenate([g.vel for g in logs])
    held = np.concatenate([g.held for g in logs])
    # row r of game g at frame t: the flat frames are scattered into [G, T] by one index
    row = np.repeat(np.arange(g_count), n)
    col = np.arange(len(row)) - np.repeat(np.cumsum(n) - n, n)
    valid = np.zeros((g_count, t_max), bool)
    valid[row, col] = True
    last = np.cumsum(n) - 1
    out_pos = np.repeat(pos[last][:, None], t_max, axis=1)
    out_pos[row, col] = pos
    out_vel = np.zeros((g_count, t_max, N_PUCKS, 2), np.float32)
    out_vel[row, col] = vel
    out_held = np.zeros((g_count, t_max), np.int8)
    out_held[row, col] = held
    targets = np.array([world_targets(g.world) for g in logs], bool)
    return Stacked(out_pos.astype(np.float32), out_vel, out_held, valid, n, targets)


class Periods(NamedTuple):
    """The control periods of G games, P in all, and the frame labels.

    Per period [P]: game (index into the stacked games), puck (1..4), grab and release (the
    grab state a - 1 and the release state b, frames), frames (b - a + 1, controlled
    frames), label and primary (indices into :data:`CODES`: the strict and the primary label),
    flags bool [P, 7] (:data:`PREDICATES`),
    released bool; the quantities behind the predicates: grab_speed, release_speed (m/s),
    min_gap (the smallest gap to another target during the period, m; inf if none),
    start_gap (that target's gap at the grab state), reversals (most velocity reversals in a
    shake window), speed_ratio (release speed / grab speed),
    first_contact_s (s from release to k's first touch of any puck within ``follow_s``;
    inf if none; NaN if not released), away (the smallest growth of the distance to a target
    from grab to release, m; NaN for a target puck in "paper"), target_held bool.
    frame_label int8 [G, T]: per frame, the primary label of the period it belongs to (follow-through
    included), :data:`WATCHING`, or :data:`PAD` beyond the game's end.
    """

    game: np.ndarray
    puck: np.ndarray
    grab: np.ndarray
    release: np.ndarray
    frames: np.ndarray
    label: np.ndarray
    primary: np.ndarray
    flags: np.ndarray
    released: np.ndarray
    grab_speed: np.ndarray
    release_speed: np.ndarray
    min_gap: np.ndarray
    start_gap: np.ndarray
    reversals: np.ndarray
    speed_ratio: np.ndarray
    first_contact_s: np.ndarray
    away: np.ndarray
    target_held: np.ndarray
    frame_label: np.ndarray


def classify(logs, cfg: StrategyConfig = StrategyConfig()) -> Periods:
    """Label every control period of ``logs`` (a sequence of GameLogs, or :class:`Stacked`).

    Vectorised over all frames of all games (numpy; no loop over games or periods)."""
    if not isinstance(cfg, StrategyConfig):
        raise ValueError(f"cfg must be a StrategyConfig, got {type(cfg).__name__}")
    s = logs if isinstance(logs, Stacked) else stack_logs(logs)
    g_count, t_max = s.held.shape
    # the valid frames of all games, one after another (row-major: game by game)
    game_of, frame_of = np.nonzero(s.valid)                             # [N] each
    n_flat = len(game_of)
    h = s.held[s.valid].astype(np.int64)                                # [N]
    c = np.concatenate([[0], h[:-1]])                                   # ctl: held one frame back
    c[frame_of == 0] = 0
    pos = s.pos[s.valid]                                                # [N, 4, 2] float32
    vel = s.vel[s.valid]
    targets = s.targets[game_of]                                        # [N, 4]
    offsets = np.concatenate([[0], np.cumsum(s.n_frames)])
    last_frame = offsets[game_of + 1] - 1                               # flat index, [N]

    # pairwise gaps (centre distance - 2 radii), inf on the diagonal: [N, 4, 4]
    diff = pos[:, :, None, :] - pos[:, None, :, :]
    d = np.sqrt(np.einsum("nijk,nijk->nij", diff, diff)) - np.float32(2 * cfg.radius)
    d[:, np.arange(N_PUCKS), np.arange(N_PUCKS)] = np.inf
    speed = np.sqrt(np.einsum("nij,nij->ni", vel, vel))                 # [N, 4]

    # periods: maximal runs of ctl == k > 0 (runs never cross games: ctl[:, 0] = 0)
    prev = np.concatenate([[0], c[:-1]])
    nxt = np.concatenate([c[1:], [0]])
    starts = np.flatnonzero((c > 0) & (c != prev))                      # a [P]
    stops = np.flatnonzero((c > 0) & (c != nxt))                        # b [P]
    n_p = len(starts)
    k = c[starts] - 1                                                   # puck index 0..3 [P]
    game = game_of[starts]
    grab, rel = starts - 1, stops
    is_start = np.zeros(n_flat, bool)
    is_start[starts] = True
    pid = np.cumsum(is_start) - 1                                       # [N]
    pid = np.where(c > 0, pid, -1)

    kf = np.clip(c - 1, 0, N_PUCKS - 1)                                 # controlled puck per frame
    rows = np.arange(n_flat)
    other_target = targets.copy()                                      # [N, 4]: targets of the held puck
    other_target[rows, kf] = False
    gap_k = d[rows, kf]                                                 # [N, 4]: gaps of the held puck
    touch_k = gap_k < cfg.contact_gap
    touch_target = np.any(touch_k & other_target, axis=-1) & (c > 0)    # [N]
    touch_puck = np.any(touch_k, axis=-1) & (c > 0)
    x0, x1, y0, y1 = cfg.interior
    pk = pos[rows, kf]                                                  # [N, 2]
    reach = cfg.radius + cfg.contact_gap
    touch_wall = ((pk[:, 0] < x0 + reach) | (pk[:, 0] > x1 - reach) | (pk[:, 1] < y0 + reach)
                  | (pk[:, 1] > y1 - reach)) & (c > 0)
    target_held = targets[starts, k] if n_p else np.zeros(0, bool)

    def seg(op, a, fill):
        """op over each period's frames a..b of a [N, ...] -> [P, ...]."""
        if n_p == 0:
            return np.zeros((0,) + a.shape[1:], a.dtype)
        padded = np.concatenate([a, np.full((1,) + a.shape[1:], fill, a.dtype)])
        idx = np.stack([starts, stops + 1], 1).reshape(-1)
        return op.reduceat(padded, idx, axis=0)[::2]

    knock = seg(np.logical_or, touch_target, False)
    touched = seg(np.logical_or, touch_puck, False)

    # encroaching: per other target j, the gap falls below d from at least d, with no touch
    gap_in = np.where(other_target, gap_k, np.inf)                      # [N, 4]
    min_gap_j = seg(np.minimum, gap_in, np.inf)                         # [P, 4]
    start_gap_j = np.where(other_target[starts], d[grab, k], np.inf) if n_p else np.zeros((0, 4))
    enc_j = ((start_gap_j >= cfg.encroach_gap) & np.isfinite(start_gap_j)
             & (min_gap_j < cfg.encroach_gap) & (min_gap_j >= cfg.contact_gap))
    encroach = target_held & np.any(enc_j, axis=-1) & ~knock
    jmin = np.argmin(min_gap_j, axis=-1) if n_p else np.zeros(0, np.int64)
    min_gap = min_gap_j[np.arange(n_p), jmin] if n_p else np.zeros(0)
    start_gap = start_gap_j[np.arange(n_p), jmin] if n_p else np.zeros(0)

    speed_k = speed[rows, kf]                                           # [N]
    grab_speed = speed[grab, k] if n_p else np.zeros(0)
    release_speed = speed[rel, k] if n_p else np.zeros(0)
    ratio = np.where(grab_speed > 0, release_speed / np.maximum(grab_speed, 1e-12), np.inf)

    # shaking: reversals of the held puck's velocity, counted in a sliding window
    vel_k = vel[rows, kf]                                               # [N, 2]
    sig = (c > 0) & (speed_k > cfg.shake_speed)
    last_sig = np.maximum.accumulate(np.where(sig, rows, -1))           # last significant <= t
    before = np.concatenate([[-1], last_sig[:-1]])                      # last significant < t
    run_start = np.maximum.accumulate(np.where((c > 0) & (c != prev), rows, 0))
    same_run = (before >= run_start) & (before >= 0)
    dots = np.einsum("ij,ij->i", vel_k, vel_k[np.maximum(before, 0)])
    bumps = np.cumsum(touch_puck | touch_wall)
    bumped = bumps - bumps[np.maximum(before, 0)] > 0                   # a contact in (before, t]
    rev = sig & same_run & (dots < 0) & ~bumped
    cum = np.cumsum(rev)
    w = cfg.frames(cfg.shake_window_s)
    lo = np.maximum(rows - w, run_start - 1)                            # window (t - w, t], in run
    in_window = cum - np.where(lo >= 0, cum[np.maximum(lo, 0)], 0)
    reversals = seg(np.maximum, np.where(c > 0, in_window, 0), 0)
    shake = reversals >= cfg.shake_reversals

    # release and follow-through: k's touches within follow_s after the release state b
    released = (h[rel] != (k + 1)) if n_p else np.zeros(0, bool)
    f = cfg.frames(cfg.follow_s)
    idx = rel[:, None] + 1 + np.arange(f)[None, :]                      # [P, F]
    inside = idx <= last_frame[rel][:, None] if n_p else np.zeros((0, f), bool)
    idx_c = np.minimum(idx, n_flat - 1)
    regrab = np.cumsum(c[idx_c] == (k + 1)[:, None], axis=1) > 0
    free = inside & ~regrab & released[:, None]                         # [P, F]
    gap_f = d[idx_c, k[:, None]]                                        # [P, F, 4]
    touch_f = (gap_f < cfg.contact_gap) & free[..., None]
    hit_any = np.any(touch_f, axis=(1, 2))
    tgt_p = other_target[starts] if n_p else np.zeros((0, 4), bool)    # targets of k
    hit_target = np.any(touch_f & tgt_p[:, None, :], axis=(1, 2))
    first = np.argmax(np.any(touch_f, axis=2), axis=1)
    first_contact = np.where(hit_any, (first + 1) * cfg.dt, np.inf)
    first_contact = np.where(released, first_contact, np.nan)
    fast = released & (release_speed > cfg.throw_speed)
    launch = fast & hit_target
    throw = fast & target_held & ~touched & ~hit_any & np.all(free, axis=1)

    # controlling: fast at the grab, let go (or still held) slower by a factor, not thrown
    control = ((grab_speed > cfg.control_speed)
               & (release_speed < cfg.control_fraction * grab_speed)
               & (release_speed <= cfg.throw_speed))

    # deconfounding: a non-target moved away from every target
    if n_p:
        kk = k[:, None, None]
        dist0 = np.linalg.norm(pos[grab] - np.take_along_axis(pos[grab], kk, 1), axis=-1)
        dist1 = np.linalg.norm(pos[rel] - np.take_along_axis(pos[rel], kk, 1), axis=-1)
        grow = dist1 - dist0                                            # [P, 4]
        grow[np.arange(n_p), k] = np.inf
        grow = np.where(s.targets[game], grow, np.inf)
        has_target = np.any(s.targets[game] & (np.arange(N_PUCKS)[None] != k[:, None]), 1)
        away = np.where(has_target, grow.min(axis=1), np.nan)
        away = np.where(target_held, np.nan, away)
    else:
        away = np.zeros(0)
    deconf = ~target_held & (np.nan_to_num(away, nan=-np.inf) >= cfg.deconfound_gain)

    flags = np.stack([deconf, encroach, launch, knock, throw, shake, control], axis=1) \
        if n_p else np.zeros((0, len(PREDICATES)), bool)
    count = flags.sum(axis=1)
    label = np.where(count == 1, np.argmax(flags, axis=1) if n_p else 0,
                     np.where(count == 0, UNCLEAR, MULTIPLE)).astype(np.int8)
    primary = np.where(count > 0, np.argmax(flags, axis=1) if n_p else 0,
                       UNCLEAR).astype(np.int8)

    # frame labels: the period's frames, then its follow-through until the next control
    frame_label = np.full(n_flat, WATCHING, np.int8)
    owner = np.where(c > 0, pid, -1)
    after = np.maximum.accumulate(np.where(c > 0, rows, -1))            # last controlled frame <= t
    follow_owner = np.where(after >= 0, pid[np.maximum(after, 0)], -1)
    since = rows - after
    follow = (c == 0) & (after >= 0) & (since <= f) & (game_of[np.maximum(after, 0)] == game_of)
    owner = np.where(follow, follow_owner, owner)
    frame_label = np.where(owner >= 0, primary[np.maximum(owner, 0)] if n_p else WATCHING,
                           WATCHING).astype(np.int8)
    out_label = np.full((g_count, t_max), PAD, np.int8)
    out_label[game_of, frame_of] = frame_label

    to_game = lambda a: frame_of[a]  # noqa: E731  (flat index -> frame of its game)
    return Periods(game=game, puck=k + 1, grab=to_game(grab), release=to_game(rel),
                   frames=stops - starts + 1, label=label, primary=primary, flags=flags, released=released,
                   grab_speed=grab_speed, release_speed=release_speed, min_gap=min_gap,
                   start_gap=start_gap, reversals=reversals, speed_ratio=ratio,
                   first_contact_s=first_contact, away=away, target_held=target_held,
                   frame_label=out_label)


def period_shares(label, weights=None, n_labels: int = len(CODES)) -> np.ndarray:
    """Share of each label: label int [P] (indices into :data:`CODES`), weights [P] (default
    1: shares of periods; frames: shares of control time) -> float [n_labels] summing to 1
    (all zero where there is nothing to share)."""
    label = np.asarray(label, np.int64)
    w = np.ones(len(label)) if weights is None else np.asarray(weights, np.float64)
    if label.shape != w.shape:
        raise ValueError(f"period_shares: label {label.shape} and weights {w.shape} differ")
    total = np.bincount(label, weights=w, minlength=n_labels)[:n_labels]
    return total / total.sum() if total.sum() > 0 else total


def total_variation(p, q) -> float:
    """Total variation distance 0.5 * sum |p - q| of two distributions over the same labels."""
    p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
    if p.shape != q.shape:
        raise ValueError(f"total_variation: shapes {p.shape} and {q.shape} differ")
    return float(0.5 * np.abs(p - q).sum())

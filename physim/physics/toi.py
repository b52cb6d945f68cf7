"""Box2D 2.3's time-of-impact pass for puck-wall contacts (b2World::SolveTOI), vectorised.

Box2D does no TOI between two non-bullet dynamic bodies, and a TOI island holds one puck and
the walls it touches, so every puck's events are independent of the other pucks': the events
are solved on flat arrays of pucks, [N] = 4 pucks x the worlds gathered.

For a puck sweeping linearly from c0 to c1 against a wall face, the separation function of
b2TimeOfImpact is linear in time; we follow its root finder step by step (first a bisection,
then the secant rule, stopping once within the tolerance of the target distance) so that the
time it returns is the one Box2D returns, not the exact root.

Deviation: Box2D advances a wall's sweep to the latest event it took part in, which can shift
another puck's later TOI with the same wall in the same frame; we treat pucks independently.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from physim.physics.compaction import DENSE_MAX, masked_indices, on_subset
from physim.physics.config import WorldConfig
from physim.physics.contacts import Contact, solve_contact, walls
from physim.physics.forces import EPS
from physim.physics.materialize import materialize
from physim.physics.state import N_PUCKS, N_WALLS

# Bisection, then the secant rule. The separation is linear in t, so the secant lands within
# the tolerance at once (Box2D stops there too); more steps never changed a result, bit for
# bit, on 1,500 random scenes and the benchmark workload, and cost 8% of a frame.
_ROOT_STEPS = 2


def _targets(cfg: WorldConfig):
    """b2TimeOfImpact's target distance and tolerance, in Box2D's float32 arithmetic."""
    f = np.float32
    slop = f(cfg.linear_slop)
    total = f(cfg.polygon_radius) + f(cfg.radius)
    return max(slop, f(total - f(3) * slop)), f(f(0.25) * slop)


def wall_toi(cfg: WorldConfig, w: int, c0x, c0y, c1x, c1y):
    """b2TimeOfImpact of a puck sweeping c0 -> c1 against wall w: (touching bool, t in [0, 1])."""
    return _face_toi(cfg, *walls(cfg)[w], c0x, c0y, c1x, c1y)


def _face_toi(cfg: WorldConfig, nx, ny, off, c0x, c0y, c1x, c1y):
    """wall_toi against the face n . p = off (constants, or one face per puck as [N])."""
    target, tol = _targets(cfg)
    target = jnp.float32(target)
    tol = jnp.float32(tol)

    def sep(t):
        x = (1.0 - t) * c0x + t * c1x
        y = (1.0 - t) * c0y + t * c1y
        return nx * x + ny * y - off

    s0 = nx * c0x + ny * c0y - off
    s1 = nx * c1x + ny * c1y - off
    touch0 = (s0 > 0.0) & (s0 < target + tol)
    search = (s0 > 0.0) & ~touch0 & (s1 <= target - tol)
    a1 = jnp.zeros_like(s0)
    a2 = jnp.ones_like(s0)
    sa1, sa2 = s0, s1
    found = jnp.zeros(s0.shape, bool)
    t_root = jnp.ones_like(s0)
    for it in range(_ROOT_STEPS):
        if it % 2:
            denom = sa2 - sa1
            t = a1 + (target - sa1) * (a2 - a1) / jnp.where(denom == 0.0, 1.0, denom)
        else:
            t = 0.5 * (a1 + a2)
        st = sep(t)
        hit = ~found & (jnp.abs(st - target) < tol)
        t_root = jnp.where(hit, t, t_root)
        found = found | hit
        above = st > target
        move1 = ~found & above
        move2 = ~found & ~above
        a1, sa1 = jnp.where(move1, t, a1), jnp.where(move1, st, sa1)
        a2, sa2 = jnp.where(move2, t, a2), jnp.where(move2, st, sa2)
    touching = touch0 | (search & found)
    return touching, jnp.where(touch0, 0.0, t_root)


def one_wall_per_axis(cfg: WorldConfig) -> bool:
    """Whether a frame's sweep can come near at most one of two opposite walls.

    A sweep is at most the travel cap plus the position solver's corrections long; if that
    is shorter than the arena between the two faces less the TOI reach at both, only the
    wall on the side of the sweep's midpoint can have an event.
    """
    target, tol = _targets(cfg)
    length = cfg.max_translation + cfg.position_iterations * cfg.max_linear_correction
    lo_x, hi_x, lo_y, hi_y = cfg.interior
    return length < min(hi_x - lo_x, hi_y - lo_y) - 2.0 * float(target + tol)


def earliest_event(cfg: WorldConfig, c0x, c0y, c1x, c1y, alpha0):
    """The earliest wall event of each puck: (event bool [N], alpha [N], wall int32 [N]).

    Walls are tried in order (bottom, top, left, right; the first of equal times wins). When
    ``one_wall_per_axis`` holds, only the one bottom-or-top and the one left-or-right wall
    on the side of the sweep's midpoint are solved, in that order, which gives the same.
    """
    geo = walls(cfg)
    if one_wall_per_axis(cfg):
        lo_x, hi_x, lo_y, hi_y = cfg.interior
        cands = []
        for low, mid2, c0, c1 in ((0, lo_y + hi_y, c0y, c1y), (2, lo_x + hi_x, c0x, c1x)):
            first = c0 + c1 < jnp.float32(mid2)
            pick = lambda i: jnp.where(first, jnp.float32(geo[low][i]),  # noqa: E731
                                       jnp.float32(geo[low + 1][i]))
            cands.append((jnp.where(first, low, low + 1).astype(jnp.int32),
                          (pick(0), pick(1), pick(2))))
    else:
        cands = [(jnp.int32(w), geo[w]) for w in range(N_WALLS)]
    best = jnp.ones_like(c0x)
    wall = jnp.zeros(c0x.shape, jnp.int32)
    for w, face in cands:
        touching, t = _face_toi(cfg, *face, c0x, c0y, c1x, c1y)
        alpha = jnp.where(touching, jnp.minimum(alpha0 + (1.0 - alpha0) * t, 1.0), 1.0)
        better = alpha < best
        best = jnp.where(better, alpha, best)
        wall = jnp.where(better, w, wall)
    event = best <= 1.0 - 10.0 * EPS
    return event, best, wall


def solve_event(cfg: WorldConfig, event, alpha, wall, c0x, c0y, c1x, c1y, vx, vy, alpha0,
                inv_mass):
    """Process one TOI event per puck where ``event``: advance to the TOI, solve, integrate.

    All arrays [N]. Returns the new sweep and velocity (c0x, c0y, c1x, c1y, vx, vy, alpha0);
    pucks without an event come back unchanged.
    """
    geo = walls(cfg)
    wnx = jnp.asarray([g[0] for g in geo], jnp.float32)[wall]
    wny = jnp.asarray([g[1] for g in geo], jnp.float32)[wall]
    woff = jnp.asarray([g[2] for g in geo], jnp.float32)[wall]
    slop = jnp.float32(cfg.linear_slop)
    reach = np.float32(cfg.polygon_radius) + np.float32(cfg.radius)
    skin = jnp.float32(cfg.polygon_radius)
    radius = jnp.float32(cfg.radius)
    beta_toi = jnp.float32(cfg.toi_baumgarte)
    max_c = jnp.float32(cfg.max_linear_correction)

    # b2Sweep::Advance to the TOI.
    beta = (alpha - alpha0) / (1.0 - alpha0)
    x = c0x + beta * (c1x - c0x)
    y = c0y + beta * (c1y - c0y)

    # The island: the TOI contact first, then the other walls this puck touches there.
    others = [event & (wall != w) & (nx * x + ny * y - off <= reach)
              for w, (nx, ny, off) in enumerate(geo)]
    island = [(event, wnx, wny, woff)] + [
        (others[w], jnp.float32(nx), jnp.float32(ny), jnp.float32(off))
        for w, (nx, ny, off) in enumerate(geo)]

    def pos_iter(carry):
        x, y, _, it = carry
        min_sep = jnp.zeros_like(x)
        for act, nx, ny, off in island:
            sep = (nx * x + ny * y - off - skin) - radius  # radiusA, then radiusB
            min_sep = jnp.minimum(min_sep, jnp.where(act, sep, 0.0))
            corr = jnp.clip(beta_toi * (sep + slop), -max_c, 0.0)
            imp = jnp.where(act, -corr / inv_mass, 0.0)
            x = x + inv_mass * imp * nx
            y = y + inv_mass * imp * ny
        ok = min_sep >= -1.5 * slop
        return x, y, ok, it + 1

    def pos_cond(carry):
        _, _, ok, it = carry
        return (it < cfg.toi_position_iterations) & ~jnp.all(ok)

    # Every puck iterates until its own island is solved: keep solved ones fixed.
    def masked_iter(carry):
        x, y, ok, it = carry
        nx_, ny_, ok_new, it = pos_iter((x, y, ok, it))
        return (jnp.where(ok, x, nx_), jnp.where(ok, y, ny_), ok | ok_new, it)

    x, y, _, _ = jax.lax.while_loop(pos_cond, masked_iter,
                                    (x, y, ~event, jnp.int32(0)))

    # Velocity constraints at the solved position: restitution, no warm start. Stored once
    # (physim.physics.materialize): every later output would otherwise repeat the 8 x 5 solves.
    def velocity(x, vx, vy, island, inv_mass):
        thr = jnp.float32(cfg.velocity_threshold)
        rest = jnp.float32(cfg.restitution)
        cons = []
        for act, nx, ny, _ in island:
            vrel = nx * vx + ny * vy
            bias = jnp.where(vrel < -thr, -rest * vrel, 0.0)
            nm = jnp.where(act, 1.0 / inv_mass, 0.0)
            zero = jnp.zeros_like(x)
            cons.append(Contact(None, 0, None, act, jnp.broadcast_to(nx, x.shape),
                                jnp.broadcast_to(ny, x.shape), nm, bias, zero, zero))
        lvx, lvy = [vx], [vy]  # one body: the puck, as index 0 of the solver's body lists
        for _ in range(cfg.velocity_iterations):
            cons = [solve_contact(cfg, c, lvx, lvy, [inv_mass]) for c in cons]
        return lvx[0], lvy[0]

    vx0, vy0 = vx, vy
    vx, vy = materialize(velocity, x, vx, vy, island, inv_mass)

    # Integrate the rest of the frame, with Box2D's travel cap.
    h = (1.0 - alpha) * jnp.float32(cfg.dt)
    vx, vy = cap_velocity(cfg, vx, vy, h)
    nx1 = x + h * vx
    ny1 = y + h * vy
    keep = lambda new, old: jnp.where(event, new, old)  # noqa: E731
    return (keep(x, c0x), keep(y, c0y), keep(nx1, c1x), keep(ny1, c1y),
            keep(vx, vx0), keep(vy, vy0), keep(alpha, alpha0))


def cap_velocity(cfg: WorldConfig, vx, vy, h):
    """Box2D's b2_maxTranslation: scale v so that one step moves at most max_translation."""
    tx = h * vx
    ty = h * vy
    t2 = tx * tx + ty * ty
    big = t2 > cfg.max_translation**2
    ratio = cfg.max_translation / jnp.sqrt(jnp.where(big, t2, 1.0))
    return jnp.where(big, vx * ratio, vx), jnp.where(big, vy * ratio, vy)


def _events(cfg: WorldConfig, c0x, c0y, c1x, c1y, vx, vy, inv_mass):
    """Up to ``max_toi_events`` events per puck, earliest first: returns (c1x, c1y, vx, vy).

    The events run in a ``lax.fori_loop`` (one copy of the event in the compiled program)."""

    def one(_, o):
        event, alpha, wall = earliest_event(cfg, o[0], o[1], o[2], o[3], o[6])
        return jax.lax.cond(
            jnp.any(event),
            lambda o: solve_event(cfg, event, alpha, wall, *o, inv_mass),
            lambda o: o, o)

    alpha0 = jnp.zeros_like(c0x)
    _, _, c1x, c1y, vx, vy, _ = jax.lax.fori_loop(0, cfg.max_toi_events, one,
                                                  (c0x, c0y, c1x, c1y, vx, vy, alpha0))
    return c1x, c1y, vx, vy


def solve_toi(cfg: WorldConfig, c0x, c0y, c1x, c1y, vx, vy, inv_mass):
    """The whole TOI pass for pucks sweeping c0 -> c1: returns (c1x, c1y, vx, vy).

    Every argument is a tuple of 4 [B] arrays (one per puck), and so is every result. Only
    pucks that start or end the frame near a wall can have an event, and they are few
    (about 2% of the pucks in the benchmark's workload): in a large batch they are gathered
    into flat buffers of B / 32 (at least 8) pucks, solved there and scattered back; in a
    small one (B <= ``DENSE_MAX``, one observer episode) the worlds holding one are
    gathered, in a buffer of B / 4 worlds (``physim.physics.compaction``).
    """
    target, tol = _targets(cfg)
    near = []
    for k in range(N_PUCKS):
        m = jnp.zeros(c0x[0].shape, bool)
        for nx, ny, off in walls(cfg):
            s = jnp.minimum(nx * c0x[k] + ny * c0y[k], nx * c1x[k] + ny * c1y[k]) - off
            m = m | (s < target + tol)
        near.append(m)
    ops = (c0x, c0y, c1x, c1y, vx, vy, inv_mass)
    n = c0x[0].shape[0]
    if n > DENSE_MAX:
        return _on_pucks(cfg, near, ops, (c1x, c1y, vx, vy), cap=max(8, n // 32))

    def fn(ops, valid):
        flat = [jnp.concatenate(a) for a in ops]
        out = _padded_events(cfg, *flat, jnp.concatenate([valid] * N_PUCKS))
        return tuple(tuple(jnp.split(a, N_PUCKS)) for a in out)

    any_near = functools.reduce(jnp.logical_or, near)
    return on_subset(any_near, fn, ops, (c1x, c1y, vx, vy), cap=max(8, n // 4))


def _padded_events(cfg: WorldConfig, c0x, c0y, c1x, c1y, vx, vy, inv_mass, valid):
    """``_events`` on flat [N] pucks of which ``valid`` are real: a padding slot sweeps
    through the middle of the arena, where it never meets a wall."""
    mid_x = jnp.float32(0.5 * (cfg.interior[0] + cfg.interior[1]))
    mid_y = jnp.float32(0.5 * (cfg.interior[2] + cfg.interior[3]))
    c0x, c1x = jnp.where(valid, c0x, mid_x), jnp.where(valid, c1x, mid_x)
    c0y, c1y = jnp.where(valid, c0y, mid_y), jnp.where(valid, c1y, mid_y)
    return _events(cfg, c0x, c0y, c1x, c1y, vx, vy, inv_mass)


def _on_pucks(cfg: WorldConfig, near, ops, out, cap: int):
    """The events of the pucks where ``near`` (4 x bool [B]), ``cap`` pucks at a time.

    ops and out: tuples of per-puck 4-tuples of [B] arrays. A slot of the flat buffer is
    puck p of world w (flat index p B + w); each op is gathered from the puck's own array
    and each result scattered back to it, so no whole-batch array is concatenated or
    split. An op that is also an output is read from the loop's copy of it, as in
    ``physim.physics.compaction``.
    """
    n = near[0].shape[0]
    count, take = masked_indices(jnp.concatenate(near), cap)
    alias = [next((i for i, o in enumerate(out) if o is a), None) for a in ops]

    def gather(arrays, puck, world):
        got = [jnp.take(a, world, mode="clip") for a in arrays]
        return functools.reduce(lambda acc, p: jnp.where(puck == p, got[p], acc),
                                range(1, N_PUCKS), got[0])

    def body(carry):
        k, cur = carry
        flat = take(k * cap)  # int32 [cap], N_PUCKS * n past the last one
        puck, world = flat // n, flat % n
        src = [a if i is None else cur[i] for a, i in zip(ops, alias)]
        res = _padded_events(cfg, *[gather(a, puck, world) for a in src], flat < N_PUCKS * n)
        new = tuple(tuple(o[p].at[jnp.where(puck == p, world, n)].set(r, mode="drop")
                          for p in range(N_PUCKS)) for o, r in zip(cur, res))
        return k + 1, new

    _, out = jax.lax.while_loop(lambda c: c[0] * cap < count, body, (jnp.int32(0), out))
    return out

"""Contacts and Box2D 2.3's sequential-impulse solver (b2ContactSolver), for circles.

Bodies have fixed rotation, so every angular term of Box2D's solver vanishes and a contact is
its normal, its two accumulated impulses and its two effective masses. Walls are static boxes
(b2PolygonShape, skin radius 0.01 m); a puck inside the arena always touches a wall on the
face region, so a puck-wall manifold is a plane contact with the wall as body A.

Layout as in ``physim.physics.forces``: per-puck tuples of [B] arrays. Contact order (which matters
for Gauss-Seidel when a puck has several contacts): the six puck-puck pairs in ``PAIRS``
order, then puck 0..3 against walls bottom, top, left, right. Box2D orders contacts by its
island search, which depends on creation history; this fixed order is a documented deviation.
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from physim.physics.config import WorldConfig
from physim.physics.forces import EPS
from physim.physics.state import N_PUCKS, N_WALLS, PAIRS


def walls(cfg: WorldConfig):
    """[(nx, ny, offset)] per wall: the face plane n . p = offset, n pointing into the arena."""
    f = np.float32
    t = f(cfg.wall_half_thickness)
    y1 = f(f(cfg.height) - t)  # face midpoints, as Box2D forms them in float32
    x1 = f(f(cfg.width) - t)
    return ((0.0, 1.0, t), (0.0, -1.0, -y1), (1.0, 0.0, t), (-1.0, 0.0, -x1))


def face_distance(cfg: WorldConfig, w: int, x, y):
    """The same distance in b2CollidePolygonAndCircle's arithmetic: n . ((p - body) - vertex)."""
    bx, by, vx, vy = _wall_bodies(cfg)[w]
    nx, ny, _ = walls(cfg)[w]
    return nx * ((x - bx) - vx) + ny * ((y - by) - vy)


def _wall_bodies(cfg: WorldConfig):
    """(body x, body y, face vertex x, y in the body frame) of each wall box, float32."""
    f = np.float32
    w, h, t = f(cfg.width), f(cfg.height), f(cfg.wall_half_thickness)
    hw, hh = f(w / f(2)), f(h / f(2))
    return ((hw, f(0), hw, t), (hw, h, -hw, -t), (f(0), hh, t, -hh), (w, hh, -t, hh))


class Contact(NamedTuple):
    """One potential contact; ``a`` is None for a wall (static body A)."""

    a: Optional[int]
    b: int
    wall: Optional[int]
    active: jax.Array  # bool [B]: touching at the start of the frame
    nx: jax.Array  # normal, from A to B
    ny: jax.Array
    normal_mass: jax.Array  # 0 where inactive, so inactive contacts never act
    bias: jax.Array  # restitution velocity bias
    ni: jax.Array  # accumulated normal impulse
    ti: jax.Array  # accumulated tangent impulse


def touching(cfg: WorldConfig, px, py):
    """Which contacts have a manifold point at these positions (b2CollideCircles/PolygonAndCircle).

    Returns (pair [6 x [B] bool], wall [4 x 4 x [B] bool]).
    """
    rr = jnp.float32((2 * cfg.radius) ** 2)
    pair = []
    for i, j in PAIRS:
        dx = px[j] - px[i]
        dy = py[j] - py[i]
        pair.append(dx * dx + dy * dy <= rr)
    reach = np.float32(cfg.polygon_radius) + np.float32(cfg.radius)  # float32, as Box2D adds
    wall = [[face_distance(cfg, w, px[k], py[k]) <= reach for w in range(N_WALLS)]
            for k in range(N_PUCKS)]
    return pair, wall


def build_contacts(cfg: WorldConfig, px, py, vx, vy, inv_mass, pair_touch, wall_touch,
                   pair_imp, wall_imp):
    """Initialise velocity constraints (InitializeVelocityConstraints) at positions px, py.

    vx, vy: velocities after integration, before warm starting (Box2D computes the
    restitution bias from these). pair_imp: 6 x (normal, tangent) [B]; wall_imp: 4 x 4 x (n, t).
    """
    thr = jnp.float32(cfg.velocity_threshold)
    rest = jnp.float32(cfg.restitution)
    contacts = []
    for c, (i, j) in enumerate(PAIRS):
        act = pair_touch[c]
        dx = px[j] - px[i]
        dy = py[j] - py[i]
        d2 = dx * dx + dy * dy
        ok = d2 > EPS * EPS
        inv_d = 1.0 / jnp.sqrt(jnp.where(ok, d2, 1.0))  # b2Vec2::Normalize multiplies
        nx = jnp.where(ok, dx * inv_d, 1.0)
        ny = jnp.where(ok, dy * inv_d, 0.0)
        k = inv_mass[i] + inv_mass[j]
        nm = jnp.where(act, 1.0 / k, 0.0)
        vrel = nx * (vx[j] - vx[i]) + ny * (vy[j] - vy[i])
        bias = jnp.where(vrel < -thr, -rest * vrel, 0.0)
        ni = jnp.where(act, pair_imp[c][0], 0.0)
        ti = jnp.where(act, pair_imp[c][1], 0.0)
        contacts.append(Contact(i, j, None, act, nx, ny, nm, bias, ni, ti))
    for k in range(N_PUCKS):
        for w, (wnx, wny, _) in enumerate(walls(cfg)):
            act = wall_touch[k][w]
            nx = jnp.full_like(px[k], wnx)
            ny = jnp.full_like(px[k], wny)
            nm = jnp.where(act, 1.0 / inv_mass[k], 0.0)
            vrel = wnx * vx[k] + wny * vy[k]
            bias = jnp.where(vrel < -thr, -rest * vrel, 0.0)
            ni = jnp.where(act, wall_imp[k][w][0], 0.0)
            ti = jnp.where(act, wall_imp[k][w][1], 0.0)
            contacts.append(Contact(None, k, w, act, nx, ny, nm, bias, ni, ti))
    return contacts


def _apply(c: Contact, vx, vy, inv_mass, px_imp, py_imp):
    """vA -= mA P, vB += mB P (in place on the python lists vx, vy)."""
    if c.a is not None:
        vx[c.a] = vx[c.a] - inv_mass[c.a] * px_imp
        vy[c.a] = vy[c.a] - inv_mass[c.a] * py_imp
    vx[c.b] = vx[c.b] + inv_mass[c.b] * px_imp
    vy[c.b] = vy[c.b] + inv_mass[c.b] * py_imp


def _rel_vel(c: Contact, vx, vy):
    if c.a is None:
        return vx[c.b], vy[c.b]
    return vx[c.b] - vx[c.a], vy[c.b] - vy[c.a]


def warm_start(contacts, vx, vy, inv_mass):
    """Apply the stored impulses (b2ContactSolver::WarmStart). Returns new (vx, vy) tuples."""
    vx, vy = list(vx), list(vy)
    for c in contacts:
        tx, ty = c.ny, -c.nx
        _apply(c, vx, vy, inv_mass, c.ni * c.nx + c.ti * tx, c.ni * c.ny + c.ti * ty)
    return tuple(vx), tuple(vy)


def solve_contact(cfg: WorldConfig, c: Contact, vx, vy, inv_mass):
    """One contact of one velocity iteration: friction first, then the normal.

    Updates the python lists vx, vy in place and returns the contact with new impulses.
    """
    mu = jnp.float32(cfg.friction)
    tx, ty = c.ny, -c.nx
    dvx, dvy = _rel_vel(c, vx, vy)
    vt = dvx * tx + dvy * ty
    max_f = mu * c.ni
    new_t = jnp.clip(c.ti - c.normal_mass * vt, -max_f, max_f)
    lam = new_t - c.ti
    _apply(c, vx, vy, inv_mass, lam * tx, lam * ty)
    dvx, dvy = _rel_vel(c, vx, vy)
    vn = dvx * c.nx + dvy * c.ny
    new_n = jnp.maximum(c.ni - c.normal_mass * (vn - c.bias), 0.0)
    lam = new_n - c.ni
    _apply(c, vx, vy, inv_mass, lam * c.nx, lam * c.ny)
    return c._replace(ni=new_n, ti=new_t)


def _bodies(c: Contact):
    return (c.b,) if c.a is None else (c.a, c.b)


def when_any(active, fn, operands):
    """``fn(operands)`` if any world of the batch has ``active``, else the operands unchanged.

    Contacts are rare and the worlds of one batch block tend to collide together, so most
    contacts are inactive in the whole block: this skips them. A real branch at top level;
    under a user's vmap it becomes a select (correct, just no faster).
    """
    return jax.lax.cond(jnp.any(active), fn, lambda o: o, operands)


def _groups(contacts):
    """Consecutive contacts solved under one branch: each puck pair alone, and each puck's
    four walls together (a puck rarely touches two walls, so one test covers all four)."""
    groups, walls_of = [], {}
    for n, c in enumerate(contacts):
        if c.a is None:
            if c.b not in walls_of:
                walls_of[c.b] = []
                groups.append(walls_of[c.b])
            walls_of[c.b].append(n)
        else:
            groups.append([n])
    return groups


def solve_velocity(cfg: WorldConfig, contacts, vx, vy, inv_mass, iterations: int):
    """Sequential impulses over all contacts (b2ContactSolver::SolveVelocityConstraints).

    Returns (vx, vy, contacts with accumulated impulses). The iterations run in a
    ``lax.fori_loop`` (one copy of the sweep in the compiled program, not ``iterations``).
    """
    contacts = list(contacts)
    groups = _groups(contacts)

    def sweep(_, carry):
        vx, vy, imps = list(carry[0]), list(carry[1]), list(carry[2])
        for group in groups:
            ids = sorted({b for n in group for b in _bodies(contacts[n])})

            def run(ops, group=group, ids=ids):
                bx, by, gimps = ops
                lx, ly = [None] * N_PUCKS, [None] * N_PUCKS
                for k, b in enumerate(ids):
                    lx[b], ly[b] = bx[k], by[k]
                out = []
                for n, (ni, ti) in zip(group, gimps):
                    c2 = solve_contact(cfg, contacts[n]._replace(ni=ni, ti=ti), lx, ly, inv_mass)
                    out.append((c2.ni, c2.ti))
                return [lx[b] for b in ids], [ly[b] for b in ids], out

            active = functools.reduce(jnp.logical_or, [contacts[n].active for n in group])
            bx, by, gimps = when_any(active, run, ([vx[b] for b in ids], [vy[b] for b in ids],
                                                   [imps[n] for n in group]))
            for k, b in enumerate(ids):
                vx[b], vy[b] = bx[k], by[k]
            for n, imp in zip(group, gimps):
                imps[n] = tuple(imp)
        return tuple(vx), tuple(vy), tuple(imps)

    init = (tuple(vx), tuple(vy), tuple((c.ni, c.ti) for c in contacts))
    vx, vy, imps = jax.lax.fori_loop(0, iterations, sweep, init)
    contacts = [c._replace(ni=ni, ti=ti) for c, (ni, ti) in zip(contacts, imps)]
    return vx, vy, contacts


def islands(pair_touch):
    """Island label per puck: the lowest puck index connected through touching pairs. 4 x [B]."""
    lab = [jnp.full(pair_touch[0].shape, k, jnp.int32) for k in range(N_PUCKS)]
    for _ in range(N_PUCKS - 1):
        for c, (i, j) in enumerate(PAIRS):
            m = jnp.minimum(lab[i], lab[j])
            lab[i] = jnp.where(pair_touch[c], m, lab[i])
            lab[j] = jnp.where(pair_touch[c], m, lab[j])
    return lab


def _island_min(per_puck, lab):
    """Minimum of per-puck values over each puck's island."""
    out = []
    for k in range(N_PUCKS):
        m = per_puck[k]
        for q in range(N_PUCKS):
            if q != k:
                m = jnp.where(lab[q] == lab[k], jnp.minimum(m, per_puck[q]), m)
        out.append(m)
    return out


def pair_position_fix(cfg: WorldConfig, xi, yi, xj, yj, im_i, im_j, act):
    """One puck-pair contact of the position solver: (xi, yi, xj, yj, separation or 0)."""
    slop = jnp.float32(cfg.linear_slop)
    r = jnp.float32(cfg.radius)
    dx = xj - xi
    dy = yj - yi
    length = jnp.sqrt(dx * dx + dy * dy)
    inv = jnp.where(length < EPS, 1.0, 1.0 / jnp.where(length < EPS, 1.0, length))
    nx, ny = dx * inv, dy * inv  # b2Vec2::Normalize leaves a tiny vector as it is
    sep = (dx * nx + dy * ny - r) - r  # Box2D subtracts radiusA, then radiusB
    corr = jnp.clip(jnp.float32(cfg.baumgarte) * (sep + slop),
                    -jnp.float32(cfg.max_linear_correction), 0.0)
    imp = jnp.where(act, -corr / (im_i + im_j), 0.0)
    return (xi - im_i * imp * nx, yi - im_i * imp * ny, xj + im_j * imp * nx,
            yj + im_j * imp * ny, jnp.where(act, sep, 0.0))


def wall_position_fix(cfg: WorldConfig, w: int, x, y, im, act):
    """One puck-wall contact of the position solver: (x, y, separation or 0)."""
    wnx, wny, off = walls(cfg)[w]
    slop = jnp.float32(cfg.linear_slop)
    sep = (wnx * x + wny * y - off - jnp.float32(cfg.polygon_radius)) - jnp.float32(cfg.radius)
    corr = jnp.clip(jnp.float32(cfg.baumgarte) * (sep + slop),
                    -jnp.float32(cfg.max_linear_correction), 0.0)
    imp = jnp.where(act, -corr / im, 0.0)
    return x + im * imp * wnx, y + im * imp * wny, jnp.where(act, sep, 0.0)


def island_done(cfg: WorldConfig, done, min_sep, lab):
    """Box2D's early exit: an island is solved once its smallest separation >= -3 slop."""
    island_min = _island_min(min_sep, lab)
    return [done[k] | (island_min[k] >= -3.0 * jnp.float32(cfg.linear_slop))
            for k in range(N_PUCKS)]


def solve_position(cfg: WorldConfig, px, py, inv_mass, pair_touch, wall_touch, iterations: int):
    """Box2D's position solver (SolvePositionConstraints), per island with its early exit.

    Every island iterates until the smallest separation it saw in an iteration is
    >= -3 linear_slop, at most ``iterations`` times (a ``lax.fori_loop``). Returns (px, py).
    """
    lab = islands(pair_touch)

    def sweep(_, carry):
        px, py, done = (list(a) for a in carry)
        min_sep = [jnp.zeros_like(px[0]) for _ in range(N_PUCKS)]
        for c, (i, j) in enumerate(PAIRS):
            act = pair_touch[c] & ~done[j]

            def fix(ops, i=i, j=j, act=act):
                xi, yi, xj, yj, ms_i, ms_j = ops
                xi, yi, xj, yj, s = pair_position_fix(cfg, xi, yi, xj, yj, inv_mass[i],
                                                      inv_mass[j], act)
                return xi, yi, xj, yj, jnp.minimum(ms_i, s), jnp.minimum(ms_j, s)

            px[i], py[i], px[j], py[j], min_sep[i], min_sep[j] = when_any(
                act, fix, (px[i], py[i], px[j], py[j], min_sep[i], min_sep[j]))
        for k in range(N_PUCKS):
            acts = [wall_touch[k][w] & ~done[k] for w in range(N_WALLS)]

            def fix(ops, k=k, acts=acts):
                x, y, ms = ops
                for w in range(N_WALLS):
                    x, y, s = wall_position_fix(cfg, w, x, y, inv_mass[k], acts[w])
                    ms = jnp.minimum(ms, s)
                return x, y, ms

            px[k], py[k], min_sep[k] = when_any(functools.reduce(jnp.logical_or, acts), fix,
                                                (px[k], py[k], min_sep[k]))
        done = island_done(cfg, done, min_sep, lab)
        return tuple(px), tuple(py), tuple(done)

    done = tuple(jnp.zeros_like(px[0], dtype=bool) for _ in range(N_PUCKS))
    px, py, _ = jax.lax.fori_loop(0, iterations, sweep, (tuple(px), tuple(py), done))
    return px, py

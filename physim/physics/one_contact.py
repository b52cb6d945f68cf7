"""The solver steps of a frame for worlds with exactly one contact, on the whole batch.

96% of the worlds that touch anything at the start of a frame touch exactly one thing: one
puck pair or one puck and one wall (inference workload, ``experiments/benchmark.py``; most
of the rest touch two). Such a world's island is that contact and its one or two pucks, so
Box2D's sequential impulses and position solver act on one contact between a body A (a
puck, or the static wall: inverse mass 0, velocity 0) and a body B, and every update moves
the two bodies along the contact's own normal and tangent. ``solve_one`` therefore follows
Box2D's iterations on the contact's scalars (relative normal and tangent speed, the two
accumulated impulses, the separation) and applies the totals to the bodies once. It runs
for every world at once as plain elementwise arithmetic, with no gather, scatter or branch;
the caller keeps its results only where a world has exactly one contact and solves the
worlds with several on gathered buffers (``physim.physics.contacts`` through ``physim.physics.compaction``).

Box2D's own arithmetic updates the two velocity (and position) vectors at every step; the
scalar form is the same sums in another order and differs from it by float32 rounding only
(a few ulps per frame).

The steps run as a few ``physim.physics.materialize`` stages, each storing its results, because XLA
on CPU would otherwise recompute the whole chain inside every output's fusion.

Layout as in ``physim.physics.forces``: per-puck tuples of [B] arrays.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp

from physim.physics import contacts as C
from physim.physics.config import WorldConfig
from physim.physics.forces import EPS
from physim.physics.materialize import materialize
from physim.physics.state import N_PAIRS, N_PUCKS, N_WALLS, PAIRS

N_CONTACTS = N_PAIRS + N_PUCKS * N_WALLS
NONE, SEVERAL = -1, -2  # contact codes of a world with no contact / with more than one


def contact_code(pair_touch, wall_touch):
    """Which contact a world has, int32 [B]: the contact's index (pairs 0..5 in ``PAIRS``
    order, then 6 + 4 puck + wall), NONE, or SEVERAL."""
    flags = list(pair_touch) + [t for row in wall_touch for t in row]
    count = functools.reduce(jnp.add, [f.astype(jnp.int32) for f in flags])
    index = functools.reduce(jnp.add, [jnp.where(f, jnp.int32(c), 0) for c, f in enumerate(flags)])
    return jnp.where(count == 1, index, jnp.where(count == 0, NONE, SEVERAL))


def _pick(weights, values):
    """sum_k where(weights[k], values[k], 0): the value of the one selected entry (or 0)."""
    return functools.reduce(jnp.add, [jnp.where(w, v, 0.0) for w, v in zip(weights, values)])


def _wall_index(k: int, w: int) -> int:
    return N_PAIRS + k * N_WALLS + w


def solve_one(cfg: WorldConfig, code, px, py, vx, vy, inv_mass, imp, integrate):
    """Warm start, velocity iterations, integration and position solver of one-contact worlds.

    code: int32 [B] from ``contact_code``; px, py: positions at the start of the frame; vx, vy:
    velocities after forces and damping; inv_mass: 4 x [B]; imp: warm-start impulses
    [B, 22, 2] in ``contact_code``'s order; integrate(px, py, vx, vy) -> (px, py, vx, vy)
    tuples is the frame's position integration (with the travel cap).

    Returns (px, py, vx, vy, imp) as the general solver does. Correct where
    code >= 0, and the plain integration where code is NONE; where it is SEVERAL the values
    are those of NONE and must be replaced.
    """
    setup = materialize(functools.partial(_setup, cfg), code, px, py, vx, vy, inv_mass,
                        imp)
    ma, mb, k_sum, nm, nx, ny, vn, vt, bias, ni0, ti0 = setup
    ni, ti = materialize(functools.partial(_velocity_iterations, cfg),
                         k_sum, nm, vn, vt, bias, ni0, ti0)

    def move(code, px, py, vx, vy, ma, mb, nx, ny, ni, ti):
        """The total impulse P = ni n + ti t on both bodies, then the integration."""
        is_a, is_b = _roles(code)
        tx, ty = ny, -nx
        pxi, pyi = ni * nx + ti * tx, ni * ny + ti * ty
        vx2 = [_apply(is_a[k], is_b[k], vx[k], ma * pxi, mb * pxi) for k in range(N_PUCKS)]
        vy2 = [_apply(is_a[k], is_b[k], vy[k], ma * pyi, mb * pyi) for k in range(N_PUCKS)]
        return integrate(px, py, vx2, vy2)

    nxs, nys, nvx, nvy = materialize(move, code, px, py, vx, vy, ma, mb, nx, ny, ni, ti)
    sx, sy = materialize(functools.partial(_position_correction, cfg), code, nxs, nys, k_sum)
    is_a, is_b = _roles(code)
    nxs = tuple(_apply(is_a[k], is_b[k], nxs[k], ma * sx, mb * sx) for k in range(N_PUCKS))
    nys = tuple(_apply(is_a[k], is_b[k], nys[k], ma * sy, mb * sy) for k in range(N_PUCKS))
    mine = (code[:, None] == jnp.arange(N_CONTACTS, dtype=code.dtype))[..., None]
    out = jnp.where(mine, jnp.stack([ni, ti], -1)[:, None, :], 0.0)
    return nxs, nys, tuple(nvx), tuple(nvy), out


def _apply(is_a, is_b, v, da, db):
    """v - da for body A, v + db for body B, v otherwise."""
    return jnp.where(is_a, v - da, jnp.where(is_b, v + db, v))


def _roles(code):
    """Per puck, whether it is body A / body B of the world's one contact: 2 x 4 x bool [B]."""
    is_a = [functools.reduce(jnp.logical_or, [code == c for c, (i, _) in enumerate(PAIRS)
                                              if i == k] or [jnp.zeros(code.shape, bool)])
            for k in range(N_PUCKS)]
    is_b = [functools.reduce(jnp.logical_or, [code == c for c, (_, j) in enumerate(PAIRS) if j == k]
                             + [code == _wall_index(k, w) for w in range(N_WALLS)])
            for k in range(N_PUCKS)]
    return is_a, is_b


def _walls_of(code):
    """Per wall, whether the world's one contact is with it: 4 x bool [B]."""
    return [functools.reduce(jnp.logical_or, [code == _wall_index(k, w) for k in range(N_PUCKS)])
            for w in range(N_WALLS)]


def _normal(cfg: WorldConfig, code, xs, ys, exact: bool):
    """The contact normal from A to B at positions xs, ys, and the pair's offset B - A.

    exact=False: b2CollideCircles' normalisation (InitializeVelocityConstraints);
    exact=True: b2Vec2::Normalize (the position solver). Returns (nx, ny, dx, dy).
    """
    is_a, is_b = _roles(code)
    dx = _pick(is_b, xs) - _pick(is_a, xs)
    dy = _pick(is_b, ys) - _pick(is_a, ys)
    d2 = dx * dx + dy * dy
    if exact:
        length = jnp.sqrt(d2)
        small = length < EPS
        inv = jnp.where(small, 1.0, 1.0 / jnp.where(small, 1.0, length))
        pnx, pny = dx * inv, dy * inv
    else:
        ok = d2 > EPS * EPS
        inv = 1.0 / jnp.sqrt(jnp.where(ok, d2, 1.0))
        pnx, pny = jnp.where(ok, dx * inv, 1.0), jnp.where(ok, dy * inv, 0.0)
    wall_of, geo = _walls_of(code), C.walls(cfg)
    wnx = _pick(wall_of, [jnp.float32(g[0]) for g in geo])
    wny = _pick(wall_of, [jnp.float32(g[1]) for g in geo])
    is_wall = code >= N_PAIRS
    return jnp.where(is_wall, wnx, pnx), jnp.where(is_wall, wny, pny), dx, dy


def _setup(cfg: WorldConfig, code, px, py, vx, vy, inv_mass, imp):
    """InitializeVelocityConstraints for the one contact: inverse masses of A and B, their
    sum and its inverse (0 without a contact, so that nothing acts), the normal, the relative
    normal and tangent speed, the restitution bias and the warm-start impulses."""
    f32 = jnp.float32
    is_a, is_b = _roles(code)
    has = code >= 0
    ma, mb = _pick(is_a, inv_mass), _pick(is_b, inv_mass)  # ma = 0 against a wall
    k_sum = jnp.where(has, ma + mb, 1.0)
    nm = jnp.where(has, 1.0 / k_sum, 0.0)
    nx, ny, _, _ = _normal(cfg, code, px, py, exact=False)
    dvx = _pick(is_b, vx) - _pick(is_a, vx)
    dvy = _pick(is_b, vy) - _pick(is_a, vy)
    vn = nx * dvx + ny * dvy
    vt = ny * dvx - nx * dvy  # t = (ny, -nx)
    bias = jnp.where(vn < -f32(cfg.velocity_threshold), -f32(cfg.restitution) * vn, 0.0)
    row = jnp.take_along_axis(imp, jnp.clip(code, 0, N_CONTACTS - 1)[:, None, None], axis=1)
    ni0 = jnp.where(has, row[:, 0, 0], 0.0)
    ti0 = jnp.where(has, row[:, 0, 1], 0.0)
    return ma, mb, k_sum, nm, nx, ny, vn, vt, bias, ni0, ti0


def _velocity_iterations(cfg: WorldConfig, k_sum, nm, vn, vt, bias, ni0, ti0):
    """WarmStart and SolveVelocityConstraints on the contact's scalars: returns the
    accumulated (normal, tangent) impulses. Friction comes first in each iteration, bounded
    by mu times the normal impulse so far; the normal's own chain does not depend on it."""
    mu = jnp.float32(cfg.friction)
    n, v = ni0, vn + k_sum * ni0
    bounds = []
    for _ in range(cfg.velocity_iterations):
        bounds.append(n)
        new = jnp.maximum(n - nm * (v - bias), 0.0)
        v = v + k_sum * (new - n)
        n = new
    t, v = ti0, vt + k_sum * ti0
    for b in bounds:
        new = jnp.clip(t - nm * v, -mu * b, mu * b)
        v = v + k_sum * (new - t)
        t = new
    return n, t


def _position_correction(cfg: WorldConfig, code, xs, ys, k_sum):
    """SolvePositionConstraints on the one contact: the total correction (sx, sy), applied as
    A -= mA s and B += mB s. Each pass moves the bodies along the normal and the separation
    grows by (mA + mB) times its impulse; the island stops once it is >= -3 slop."""
    f32 = jnp.float32
    slop = f32(cfg.linear_slop)
    # the separation and normal at the integrated positions, stored before the passes: each
    # pass's division is a fusion of its own, which would otherwise recompute them
    sep, pnx, pny = materialize(functools.partial(_separation, cfg), code, xs, ys)
    total = jnp.zeros_like(sep)
    done = code < 0
    for _ in range(cfg.position_iterations):
        corr = jnp.clip(f32(cfg.baumgarte) * (sep + slop), -f32(cfg.max_linear_correction), 0.0)
        imp = jnp.where(done, 0.0, -corr / k_sum)
        total = total + imp
        done = done | (sep >= -3.0 * slop)
        sep = sep + k_sum * imp
    return total * pnx, total * pny


def _separation(cfg: WorldConfig, code, xs, ys):
    """The one contact's separation (b2PositionSolverManifold) and the position solver's
    normal at positions xs, ys: (sep, nx, ny) [B]."""
    f32 = jnp.float32
    r = f32(cfg.radius)
    is_b = _roles(code)[1]
    pnx, pny, dx, dy = _normal(cfg, code, xs, ys, exact=True)
    bx, by = _pick(is_b, xs), _pick(is_b, ys)
    wall_sep = _pick(_walls_of(code), [g[0] * bx + g[1] * by - g[2] for g in C.walls(cfg)])
    sep = jnp.where(code >= N_PAIRS, (wall_sep - f32(cfg.polygon_radius)) - r,
                    (dx * pnx + dy * pny - r) - r)
    return sep, pnx, pny

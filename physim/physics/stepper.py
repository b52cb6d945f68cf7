"""One Box2D 2.3 frame (b2World::Step) for batches of puck worlds, and rollouts.

``step`` and ``rollout`` accept any leading batch axes on every argument (they broadcast
against each other) and are also safe under ``jax.vmap``. Internally the batch is flattened
to B worlds and laid out batch-minor, one [B] vector per puck and coordinate, so that XLA's
loops run over worlds.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from physim.physics import contacts as C
from physim.physics import one_contact, toi
from physim.physics.batching import STATE_TRAILING, flatten_batch, self_batching
from physim.physics.compaction import DENSE_MAX, on_subset
from physim.physics.config import WorldConfig
from physim.physics.forces import cursor_impulse, pair_forces
from physim.physics.materialize import materialize
from physim.physics.state import N_PAIRS, N_PUCKS, N_WALLS, PAIRS, PuckState
from physim.physics.validation import check_inputs


class Soa(NamedTuple):
    """Batch-minor world state: each field a tuple over pucks (and contacts) of [B] arrays."""

    px: tuple
    py: tuple
    vx: tuple
    vy: tuple
    imp: jax.Array  # [B, 22, 2]: (normal, tangent) warm-start impulse of each contact, in
    #                 the solver's order (6 pairs, then 4 pucks x 4 walls); world-major so
    #                 that gathering a world's row and picking its one contact are cheap


class Params(NamedTuple):
    """Per-world parameters in the same layout."""

    inv_mass: tuple  # 4 x [B]
    mass: tuple  # 4 x [B]
    strength: dict  # (i, j) -> [B]


def to_soa(s: PuckState) -> Soa:
    """[B, 4, 2] pytree -> Soa."""
    s = s.with_solver_state()
    pos, vel = s.pos, s.vel
    return Soa(
        px=tuple(pos[:, k, 0] for k in range(N_PUCKS)),
        py=tuple(pos[:, k, 1] for k in range(N_PUCKS)),
        vx=tuple(vel[:, k, 0] for k in range(N_PUCKS)),
        vy=tuple(vel[:, k, 1] for k in range(N_PUCKS)),
        imp=jnp.concatenate([s.pair_impulse,
                             s.wall_impulse.reshape(-1, N_PUCKS * N_WALLS, 2)], 1),
    )


def from_soa(x: Soa) -> PuckState:
    """Soa -> PuckState with [..., B, 4, 2] fields (any leading axes, e.g. lax.map's blocks)."""
    pos = jnp.stack([jnp.stack(x.px, -1), jnp.stack(x.py, -1)], -1)
    vel = jnp.stack([jnp.stack(x.vx, -1), jnp.stack(x.vy, -1)], -1)
    pair = x.imp[..., :N_PAIRS, :]
    wall = x.imp[..., N_PAIRS:, :].reshape(x.imp.shape[:-2] + (N_PUCKS, N_WALLS, 2))
    return PuckState(pos=pos, vel=vel, pair_impulse=pair, wall_impulse=wall)


def to_params(masses, forces) -> Params:
    """masses [B, 4], forces [B, 4, 4] -> Params (inverse masses, pair strengths)."""
    masses = masses.astype(jnp.float32)
    return Params(
        inv_mass=tuple(1.0 / masses[:, k] for k in range(N_PUCKS)),
        mass=tuple(masses[:, k] for k in range(N_PUCKS)),
        strength={(i, j): forces[:, i, j].astype(jnp.float32) for i, j in PAIRS},
    )


def frame(cfg: WorldConfig, x: Soa, prm: Params, obj, cursor_x, cursor_y) -> Soa:
    """One frame in Box2D 2.3 order. obj: int [B] (0 none, k = puck k-1); cursor: [B] each."""
    h = jnp.float32(cfg.dt)
    inv_m = prm.inv_mass
    masses = prm.mass
    px, py = x.px, x.py
    controlled = tuple(obj == k + 1 for k in range(N_PUCKS))

    # 1. contacts from the positions at the start of the frame
    with jax.named_scope("contact_code"):
        code = materialize(lambda px, py: one_contact.contact_code(*C.touching(cfg, px, py)),
                           px, py)

    # the cursor's impulse is applied before b2World::Step; 2. integrate velocities: forces,
    # then Box2D 2.3's Taylor-form damping
    def velocities(px, py, vx, vy, cursor_x, cursor_y):
        vx, vy = cursor_impulse(cfg, px, py, cursor_x, cursor_y, controlled, inv_m, vx, vy)
        fx, fy = pair_forces(cfg, px, py, masses, prm.strength)
        vx2, vy2 = [], []
        for k in range(N_PUCKS):
            damping = jnp.where(controlled[k], jnp.float32(cfg.control_damping),
                                jnp.float32(cfg.linear_damping))
            factor = jnp.clip(1.0 - h * damping, 0.0, 1.0)
            vx2.append((vx[k] + h * (inv_m[k] * fx[k])) * factor)
            vy2.append((vy[k] + h * (inv_m[k] * fy[k])) * factor)
        return tuple(vx2), tuple(vy2)

    with jax.named_scope("velocities"):
        vx2, vy2 = materialize(velocities, px, py, x.vx, x.vy, cursor_x, cursor_y)
    # 3. sequential impulses, warm started; 4. integrate positions; 5. position solver.
    # Worlds with no contact just integrate; those with exactly one (96% of the rest) are
    # solved on the whole batch by elementwise arithmetic (physim.physics.one_contact); the few with
    # several are gathered into small buffers for the general solver (physim.physics.compaction).
    # A batch where nothing touches (most frames of one observer episode) skips all that.
    def contacts(code, px, py, vx2, vy2, inv_m, imp):
        with jax.named_scope("one_contact"):
            base = one_contact.solve_one(cfg, code, px, py, vx2, vy2, inv_m, imp,
                                         functools.partial(_integrate, cfg))
        with jax.named_scope("several_contacts"):
            return on_subset(code == one_contact.SEVERAL, functools.partial(_solve_general, cfg),
                             (px, py, vx2, vy2, inv_m, imp), base,
                             cap=_multi_cap(px[0].shape[0]))

    def no_contacts(code, px, py, vx2, vy2, inv_m, imp):
        return _integrate(cfg, px, py, vx2, vy2) + (jnp.zeros_like(imp),)

    nx, ny, nvx, nvy, imp = jax.lax.cond(jnp.any(code != one_contact.NONE), contacts,
                                         no_contacts, code, px, py, vx2, vy2, inv_m, x.imp)
    # 6. time of impact against the walls
    with jax.named_scope("toi"):
        c1x, c1y, fvx, fvy = toi.solve_toi(cfg, px, py, nx, ny, nvx, nvy, inv_m)
    return Soa(c1x, c1y, fvx, fvy, imp)


def _solve_general(cfg: WorldConfig, ops, valid):
    """Box2D's steps 3 to 5 for any set of contacts (physim.physics.contacts), on gathered worlds.

    ops: (px, py, vx, vy, inv_mass) tuples of 4 [N] and the impulses [N, 22, 2]; valid: bool
    [N], which entries are real. Returns (px, py, vx, vy, impulses) in the same layout.
    """
    px, py, vx2, vy2, inv_m, imp = ops
    pair_imp = tuple((imp[:, c, 0], imp[:, c, 1]) for c in range(N_PAIRS))
    wall_imp = tuple(tuple((imp[:, N_PAIRS + k * N_WALLS + w, 0],
                            imp[:, N_PAIRS + k * N_WALLS + w, 1]) for w in range(N_WALLS))
                     for k in range(N_PUCKS))
    pair_touch, wall_touch = C.touching(cfg, px, py)
    pair_touch = [t & valid for t in pair_touch]
    wall_touch = [[t & valid for t in row] for row in wall_touch]
    cons = C.build_contacts(cfg, px, py, vx2, vy2, inv_m, pair_touch, wall_touch,
                            pair_imp, wall_imp)
    vx, vy = C.warm_start(cons, vx2, vy2, inv_m)
    vx, vy, cons = C.solve_velocity(cfg, cons, vx, vy, inv_m, cfg.velocity_iterations)
    nx, ny, nvx, nvy = _integrate(cfg, px, py, vx, vy)
    nx, ny = C.solve_position(cfg, nx, ny, inv_m, pair_touch, wall_touch,
                              cfg.position_iterations)
    imp = jnp.stack([jnp.stack([c.ni, c.ti], -1) for c in cons], 1)
    return nx, ny, nvx, nvy, imp


def _multi_cap(n: int) -> int:
    """Slots of the general solver's buffer for n worlds: the worlds with several contacts
    are about 0.8% of a large batch (B / 128 slots; B / 64 and B / 256 were 1-5% slower in
    paired runs); a small one (one observer episode) collides together."""
    return max(8, n // 4 if n <= DENSE_MAX else n // 128)


def _integrate(cfg: WorldConfig, px, py, vx, vy):
    """Positions after one step of v with Box2D's travel cap: (px, py, vx, vy) tuples."""
    h = jnp.float32(cfg.dt)
    out = ([], [], [], [])
    for k in range(N_PUCKS):
        cvx, cvy = toi.cap_velocity(cfg, vx[k], vy[k], h)
        for lst, v in zip(out, (px[k] + h * cvx, py[k] + h * cvy, cvx, cvy)):
            lst.append(v)
    return tuple(tuple(o) for o in out)


def _broadcast(s: PuckState, masses, forces, obj, cursor, cursor_axes: int):
    """Broadcast all inputs to one batch shape and flatten it: returns (batch, flat inputs)."""
    args = (s.with_solver_state(), jnp.asarray(masses, jnp.float32),
            jnp.asarray(forces, jnp.float32), jnp.asarray(obj, jnp.int32),
            jnp.asarray(cursor, jnp.float32))
    trailing = jax.tree_util.tree_leaves(STATE_TRAILING) + [1, 2, 0, cursor_axes]
    batch, flat = flatten_batch(args, trailing)
    return (batch,) + tuple(flat)


def _unflatten(batch, s: PuckState, lead=()):
    def f(a):
        return a.reshape(lead + batch + a.shape[len(lead) + 1:])
    return jax.tree_util.tree_map(f, s)


@functools.partial(jax.jit, static_argnums=0)
def _step(cfg: WorldConfig, s, masses, forces, obj, cursor):
    batch, s, masses, forces, obj, cursor = _broadcast(s, masses, forces, obj, cursor, 1)
    out = frame(cfg, to_soa(s), to_params(masses, forces), obj, cursor[:, 0], cursor[:, 1])
    return _unflatten(batch, from_soa(out))


def _rollout_block(cfg: WorldConfig, s: PuckState, masses, forces, obj, cursor_path,
                   pos_lanes=None):
    """One block of worlds, all T frames: (final Soa, (pos, vel) [T, B, 4, 2]); with
    ``pos_lanes`` the positions of the first that many worlds only ([T, pos_lanes, 4, 2])."""
    prm = to_params(masses, forces)
    path = jnp.swapaxes(cursor_path, 0, 1)  # [T, B, 2]
    per_frame = obj.ndim == 2  # obj [B, T]: the controlled puck of each frame

    def body(x, c):
        c, o = c if per_frame else (c, obj)
        x = frame(cfg, x, prm, o, c[:, 0], c[:, 1])
        # each frame written in the result's own layout [B, 4, 2]: a transpose of the
        # whole [T, ...] trajectory afterwards cost a tenth of the rollout
        inter = lambda u, v: jnp.stack([jnp.stack(u, -1), jnp.stack(v, -1)], -1)  # noqa: E731
        pos = inter(x.px, x.py)
        return x, (pos if pos_lanes is None else pos[:pos_lanes], inter(x.vx, x.vy))

    xs = (path, jnp.swapaxes(obj, 0, 1)) if per_frame else path
    x, (pos, vel) = jax.lax.scan(body, to_soa(s), xs)
    return x, (pos, vel)


def rollout_flat(cfg: WorldConfig, s: PuckState, masses, forces, obj, cursor_path,
                 pos_lanes=None):
    """Traceable rollout on flat inputs: s [B, 4, 2], masses [B, 4], forces [B, 4, 4], obj [B]
    (or int [B, T]: a controlled puck per frame, as in recorded games), cursor_path [B, T, 2]. Returns (final PuckState [B, ...], trajectory [T, B, 4, 2] x 2).

    ``pos_lanes`` (static int, with B <= ``cfg.block_size``): the position trajectory keeps
    only the first that many worlds, [T, pos_lanes, 4, 2] (the others' positions per frame are
    never stored; the velocities and final states of all B are).

    The B worlds run in blocks of at most ``cfg.block_size`` (lax.map), as few blocks as
    that allows and all of one size (the last one padded by less than one world per block).
    """
    s = s.with_solver_state()
    args = (s, masses, forces, obj, cursor_path)
    n = obj.shape[0]
    blk = min(cfg.block_size, n)
    blk = -(-n // -(-n // blk))  # balanced: 32,800 worlds in 32,768-blocks run as 2 x 16,400
    if blk == n:
        x, (pos, vel) = _rollout_block(cfg, *args, pos_lanes=pos_lanes)
        return from_soa(x), (pos, vel)
    if pos_lanes is not None:
        raise ValueError(f"pos_lanes needs one block: {n} worlds, block_size {cfg.block_size}")
    nb = -(-n // blk)
    pad = nb * blk - n

    def split(a):
        if pad:
            a = jnp.concatenate([a, jnp.repeat(a[-1:], pad, 0)], 0)
        return a.reshape((nb, blk) + a.shape[1:])

    blocks = jax.tree_util.tree_map(split, args)
    x, (pos, vel) = jax.lax.map(lambda a: _rollout_block(cfg, *a), blocks)
    final = jax.tree_util.tree_map(lambda a: a.reshape((nb * blk,) + a.shape[2:])[:n],
                                   from_soa(x))
    traj = tuple(jnp.moveaxis(a, 0, 1).reshape((a.shape[1], nb * blk) + a.shape[3:])[:, :n]
                 for a in (pos, vel))
    return final, traj


@functools.partial(jax.jit, static_argnums=0)
def _rollout(cfg: WorldConfig, s, masses, forces, obj, cursor_path):
    batch, s, masses, forces, obj, path = _broadcast(s, masses, forces, obj, cursor_path, 2)
    _, (pos, vel) = rollout_flat(cfg, s, masses, forces, obj, path)
    t = pos.shape[0]
    shape = lambda a: a.reshape((t,) + batch + a.shape[2:])  # noqa: E731
    return PuckState(pos=shape(pos), vel=shape(vel))


# Under jax.vmap, step and rollout are their own batching rule (physim.physics.batching): a vmapped
# call is the batched call with one more leading axis, and the lax.cond branches stay real.


@functools.lru_cache(maxsize=None)
def _vmappable(cfg: WorldConfig, kind: str):
    impl, path_axes, out_axis = (_step, 1, 0) if kind == "step" else (_rollout, 2, 1)
    trailing = jax.tree_util.tree_leaves(STATE_TRAILING) + [1, 2, 0, path_axes]
    return self_batching(functools.partial(impl, cfg), trailing, mapped_out_axis=out_axis)


def _arrays(s: PuckState, masses, forces, obj, cursor):
    """Arrays of the right dtypes, with explicit zero warm-start impulses for a fresh state."""
    return (s.with_solver_state(), jnp.asarray(masses, jnp.float32),
            jnp.asarray(forces, jnp.float32), jnp.asarray(obj, jnp.int32),
            jnp.asarray(cursor, jnp.float32))


def step(cfg: WorldConfig, s: PuckState, masses, forces, obj, cursor) -> PuckState:
    """One frame. s: [..., 4, 2] fields; masses [..., 4]; forces [..., 4, 4]; obj int [...]
    (0 = no puck, k = puck k); cursor [..., 2]. Leading axes broadcast. Returns the next state,
    with the warm-start impulses Box2D would carry into the following frame.
    """
    check_inputs(cfg, s, masses, forces, obj, cursor, path=False)
    return _vmappable(cfg, "step")(*_arrays(s, masses, forces, obj, cursor))


def rollout(cfg: WorldConfig, s: PuckState, masses, forces, obj, cursor_path) -> PuckState:
    """T frames with one controlled puck following cursor_path [..., T, 2].

    Returns the PuckState after each frame, with a leading [T] axis: pos, vel [T, ..., 4, 2].
    """
    check_inputs(cfg, s, masses, forces, obj, cursor_path, path=True)
    return _vmappable(cfg, "rollout")(*_arrays(s, masses, forces, obj, cursor_path))

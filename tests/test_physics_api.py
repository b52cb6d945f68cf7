"""The public physics API (docs/spec.md, section 7): shapes, batching, vmap, jit, bad input."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import physim
from physim.scenes import random_scenes

CFG = physim.WorldConfig()
SC = random_scenes(seed=5, n=6, n_frames=40)  # the scenes end with a wall contact
# physim.step inside jit, the scenes' arrays as arguments: one compiled program serves every
# test below that steps the 6 scenes (each distinct physics program is seconds of compile)
_STEP = jax.jit(lambda s, masses, forces, obj, cursor: physim.step(CFG, s, masses, forces, obj,
                                                                   cursor))


def STEP(s, masses, forces, obj, cursor):
    """_STEP on explicit warm-start impulses (a fresh state's None would be another trace)."""
    return _STEP(s.with_solver_state(), jnp.asarray(masses, jnp.float32),
                 jnp.asarray(forces, jnp.float32), jnp.asarray(obj, jnp.int32),
                 jnp.asarray(cursor, jnp.float32))


def _state(i=slice(None)):
    return physim.PuckState(pos=jnp.asarray(SC.pos[i], jnp.float32),
                            vel=jnp.asarray(SC.vel[i], jnp.float32))


def test_single_world_shapes():
    s = _state(0)
    s2 = physim.step(CFG, s, SC.masses[0], SC.forces[0], int(SC.obj[0]), SC.path[0, 0])
    assert s2.pos.shape == (4, 2) and s2.vel.shape == (4, 2)
    traj = physim.rollout(CFG, s, SC.masses[0], SC.forces[0], int(SC.obj[0]), SC.path[0])
    assert traj.pos.shape == (40, 4, 2) and traj.vel.shape == (40, 4, 2)


def test_batched_equals_vmapped_equals_one_by_one():
    batched = physim.rollout(CFG, _state(), SC.masses, SC.forces, SC.obj, SC.path)
    vmapped = jax.vmap(lambda s, m, f, o, p: physim.rollout(CFG, s, m, f, o, p))(
        _state(), SC.masses, SC.forces, SC.obj, SC.path)
    np.testing.assert_array_equal(np.asarray(batched.pos), np.swapaxes(vmapped.pos, 0, 1))
    for k in range(SC.n):
        one = physim.rollout(CFG, _state(k), SC.masses[k], SC.forces[k], int(SC.obj[k]),
                             SC.path[k])
        # a batch of one rounds differently: 1e-6 m over the first 12 frames, and contacts
        # grow it to about 1e-5 m by frame 40
        np.testing.assert_allclose(np.asarray(one.pos)[:12], np.asarray(batched.pos)[:12, k],
                                   atol=1e-6)
        np.testing.assert_allclose(np.asarray(one.pos), np.asarray(batched.pos)[:, k],
                                   atol=1e-4)


def test_rollout_equals_repeated_steps_and_is_deterministic():
    traj = physim.rollout(CFG, _state(), SC.masses, SC.forces, SC.obj, SC.path)
    s = _state()
    for t in range(SC.path.shape[1]):
        s = STEP(s, SC.masses, SC.forces, SC.obj, SC.path[:, t])
        np.testing.assert_allclose(np.asarray(s.pos), np.asarray(traj.pos[t]), atol=1e-6)
    again = physim.rollout(CFG, _state(), SC.masses, SC.forces, SC.obj, SC.path)
    np.testing.assert_array_equal(np.asarray(traj.pos), np.asarray(again.pos))


def test_blocked_rollout_equals_one_block_with_the_same_final_impulses():
    """rollout_flat in blocks of worlds (lax.map; the observer runs episode blocks) gives the
    trajectory and the final warm-start impulses of one block, and of repeated steps."""
    from physim.physics.stepper import rollout_flat

    sc = SC
    s = _state()
    args = (s, jnp.asarray(sc.masses, jnp.float32), jnp.asarray(sc.forces, jnp.float32),
            jnp.asarray(sc.obj, jnp.int32), jnp.asarray(sc.path, jnp.float32))
    one_final, (one_pos, one_vel) = jax.jit(lambda *a: rollout_flat(CFG, *a))(*args)
    blocked = dataclasses.replace(CFG, block_size=4)  # 6 worlds: 2 blocks of 4, one padded
    final, (pos, vel) = jax.jit(lambda *a: rollout_flat(blocked, *a))(*args)
    assert pos.shape == one_pos.shape == (40, 6, 4, 2)
    np.testing.assert_allclose(np.asarray(pos), np.asarray(one_pos), atol=1e-6)
    np.testing.assert_allclose(np.asarray(vel), np.asarray(one_vel), atol=1e-5)
    assert final.pair_impulse.shape == (6, 6, 2) and final.wall_impulse.shape == (6, 4, 4, 2)
    stepped = s
    for t in range(SC.path.shape[1]):
        stepped = STEP(stepped, sc.masses, sc.forces, sc.obj, sc.path[:, t])
    touching = float(jnp.abs(stepped.pair_impulse).sum() + jnp.abs(stepped.wall_impulse).sum())
    assert touching > 0  # the scenes end with contacts, so the impulses are compared
    for got in (final, one_final):
        np.testing.assert_allclose(np.asarray(got.pair_impulse),
                                   np.asarray(stepped.pair_impulse), atol=1e-5)
        np.testing.assert_allclose(np.asarray(got.wall_impulse),
                                   np.asarray(stepped.wall_impulse), atol=1e-5)


def test_broadcasting_hypotheses_against_one_state():
    """The inference workload: one observed state, many hypothetical masses and forces; each
    hypothesis' row is that world's own rollout. (The shapes of the README's example, whose
    compiled program this test shares.)"""
    masses, forces = SC.masses[:2], SC.forces[:2]  # [2, 4], [2, 4, 4]
    traj = physim.rollout(CFG, _state(0), masses, forces, 1, SC.path[0])
    assert traj.pos.shape == (40, 2, 4, 2)
    for h in range(2):
        one = physim.rollout(CFG, _state(0), masses[h], forces[h], 1, SC.path[0])
        np.testing.assert_allclose(np.asarray(traj.pos[:, h]), np.asarray(one.pos), atol=1e-6)
    assert not np.allclose(np.asarray(traj.pos[:, 0]), np.asarray(traj.pos[:, 1]))


def test_works_inside_jit_and_grad_free_scan():
    got = STEP(_state(), SC.masses, SC.forces, SC.obj, SC.path[:, 0])
    assert got.pos.shape == (6, 4, 2)
    want = physim.rollout(CFG, _state(), SC.masses, SC.forces, SC.obj, SC.path).pos[0]
    np.testing.assert_allclose(np.asarray(got.pos), np.asarray(want), atol=1e-6)


@pytest.mark.parametrize("bad, match", [
    (dict(pos=np.zeros((3, 2))), r"s\.pos must have shape \[\.\.\., 4, 2\]"),
    (dict(masses=np.ones(3)), r"masses must have shape"),
    (dict(forces=np.zeros((4, 3))), r"forces must have shape"),
    (dict(obj=5), r"obj must be in 0\.\.4"),
    (dict(obj=-1), r"obj must be in 0\.\.4"),
    (dict(obj=1.0), r"obj must be an integer"),
    (dict(forces=np.triu(np.ones((4, 4)), 1)), r"symmetric"),
    (dict(forces=np.eye(4)), r"zero diagonal"),
    (dict(masses=np.array([1.0, 0.0, 1.0, 1.0])), r"positive"),
    (dict(cursor=np.zeros(3)), r"cursor must have shape"),
    (dict(masses=np.ones((5, 4)), pos=np.zeros((3, 4, 2))), r"do not broadcast"),
])
def test_bad_input_is_a_clear_value_error(bad, match):
    args = dict(pos=np.ones((4, 2)), masses=np.ones(4), forces=np.zeros((4, 4)), obj=1,
                cursor=np.ones(2))
    args.update(bad)
    s = physim.PuckState(pos=args["pos"], vel=np.zeros_like(args["pos"]))
    with pytest.raises(ValueError, match=match):
        physim.step(CFG, s, args["masses"], args["forces"], args["obj"], args["cursor"])


def test_bad_path_shape():
    s = physim.PuckState(pos=np.ones((4, 2)), vel=np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"cursor_path must have shape \[\.\.\., T, 2\]"):
        physim.rollout(CFG, s, np.ones(4), np.zeros((4, 4)), 0, np.zeros(2))

"""Property tests of the physics (hypothesis): finiteness, confinement, damping, momentum."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import physim

CFG = physim.WorldConfig()
N = 8  # worlds per example, one compiled shape for every example
f32 = dict(allow_nan=False, allow_infinity=False, width=32)


@st.composite
def worlds(draw, n_frames):
    pos = draw(arrays(np.float32, (N, 4, 2), elements=st.floats(0.0, 1.0, **f32)))
    pos = pos * np.array([5.1, 3.1], np.float32) + 0.45  # anywhere inside, overlaps allowed
    vel = draw(arrays(np.float32, (N, 4, 2), elements=st.floats(-20, 20, **f32)))
    masses = draw(arrays(np.float32, (N, 4), elements=st.floats(0.5, 5.0, **f32)))
    upper = draw(arrays(np.float32, (N, 6), elements=st.floats(-10, 10, **f32)))
    forces = np.zeros((N, 4, 4), np.float32)
    iu = np.triu_indices(4, 1)
    forces[:, iu[0], iu[1]] = upper
    forces = forces + np.swapaxes(forces, 1, 2)
    obj = draw(arrays(np.int32, (N,), elements=st.integers(0, 4)))
    # any cursor path, even far outside the arena
    path = draw(arrays(np.float32, (N, n_frames // 40, 2), elements=st.floats(-5, 11, **f32)))
    path = np.repeat(path, 40, axis=1)
    return pos, vel, masses, forces, obj, path


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds(960))
def test_no_nan_and_no_escape_over_960_frames(w):
    pos, vel, masses, forces, obj, path = w
    traj = physim.rollout(CFG, physim.PuckState(pos=pos, vel=vel), masses, forces, obj, path)
    p = np.asarray(traj.pos)
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(np.asarray(traj.vel)))
    x0, x1, y0, y1 = CFG.interior
    assert p[..., 0].min() >= x0 and p[..., 0].max() <= x1
    assert p[..., 1].min() >= y0 and p[..., 1].max() <= y1


@settings(max_examples=25, deadline=None)
@given(st.floats(0.05, 3.0), st.floats(-np.pi, np.pi), st.floats(0.5, 5.0))
def test_free_puck_speed_follows_the_damping(speed, angle, mass):
    n = 30
    pos = np.array([[3.0, 2.0], [0.8, 0.8], [5.2, 0.8], [0.8, 3.2]], np.float32)
    vel = np.zeros((4, 2), np.float32)
    vel[0] = speed * np.array([np.cos(angle), np.sin(angle)])
    traj = physim.rollout(CFG, physim.PuckState(pos=pos, vel=vel), np.full(4, mass),
                          np.zeros((4, 4)), 0, np.zeros((n, 2)))
    got = np.linalg.norm(np.asarray(traj.vel)[:, 0], axis=-1)
    want = speed * (1.0 - CFG.dt * CFG.linear_damping) ** np.arange(1, n + 1)
    np.testing.assert_allclose(got, want, rtol=2e-6)
    # and the controlled puck's damping: a cursor on the puck gives no impulse, only damping 10
    path = np.repeat(pos[:1], n, axis=0)
    traj = physim.rollout(CFG, physim.PuckState(pos=pos, vel=vel * 0), np.full(4, mass),
                          np.zeros((4, 4)), 1, path)
    np.testing.assert_allclose(np.asarray(traj.pos)[:, 0], path, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(st.floats(1.0, 3.0), st.floats(1.0, 3.0), st.floats(-0.4, 0.4),
       st.floats(2.0, 4.0), st.floats(-1.0, 0.5))  # closing at >= 1.5 m/s
def test_collision_conserves_momentum(m1, m2, offset, speed, v2):
    """Two pucks collide in mid-arena, no forces, no walls touched: m v is conserved."""
    pos = np.array([[2.2, 2.0], [2.9, 2.0 + offset], [0.6, 0.6], [5.4, 0.6]], np.float32)
    vel = np.array([[speed, 0.0], [v2, 0.0], [0, 0], [0, 0]], np.float32)
    masses = np.array([m1, m2, 1.0, 1.0], np.float32)
    # 30 frames, the damping test's compiled shape; the first 22 are checked (no wall yet)
    traj = physim.rollout(CFG, physim.PuckState(pos=pos, vel=vel), masses, np.zeros((4, 4)),
                          0, np.zeros((30, 2)))
    traj = traj.replace(pos=traj.pos[:22], vel=traj.vel[:22])
    v = np.asarray(traj.vel, np.float64)
    p = (masses[None, :2, None] * v[:, :2]).sum(1)  # [T, 2]
    damp = (1.0 - np.float32(CFG.dt) * np.float32(CFG.linear_damping)) ** np.arange(1, 23)
    p0 = (masses[:2, None] * vel[:2]).sum(0)
    np.testing.assert_allclose(p, damp[:, None] * p0[None], atol=2e-5 * (1 + np.abs(p0).max()))
    d = np.linalg.norm(np.asarray(traj.pos)[:, 0] - np.asarray(traj.pos)[:, 1], axis=-1)
    assert d.min() < 2 * CFG.radius + 0.02  # they did collide

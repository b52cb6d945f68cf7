import jax
import jax.numpy as jnp
import numpy as np
import pytest

from physim.actions import (
    CURSOR_HIGH,
    CURSOR_LOW,
    EASING_NAMES,
    EASINGS,
    N_ACTIONS,
    action_name,
    action_path,
    decode_action,
    ease_all,
    eased_kind,
    encode_action,
    validate_action,
)

T = 40
ACTIONS = np.arange(N_ACTIONS, dtype=np.int32)
FAMILIES = ("quad", "cubic", "quart", "quint", "sine", "circ", "expo", "elastic", "back", "bounce")
# start cursors: episode start (0, 0), mid-arena, and near each corner
CURSORS = np.array([[0.0, 0.0], [3.0, 2.0], [0.4, 0.3], [5.6, 3.7], [0.3, 3.6], [5.7, 0.4]], np.float32)


def _clip(points):
    return np.clip(points, np.asarray(CURSOR_LOW, np.float32), np.asarray(CURSOR_HIGH, np.float32))


@pytest.fixture(scope="module")
def decoded():
    """obj [C, 645], path [C, 645, T, 2] for every cursor in CURSORS and every action."""
    f = jax.jit(jax.vmap(jax.vmap(decode_action, in_axes=(0, None)), in_axes=(None, 0)))
    obj, path = f(ACTIONS, jnp.asarray(CURSORS))
    return np.asarray(obj), np.asarray(path)


def test_easing_names_order():
    assert len(EASING_NAMES) == len(EASINGS) == 31
    expected = ("linear",) + tuple(f"{fam}-{way}" for fam in FAMILIES for way in ("in", "out", "in-out"))
    assert EASING_NAMES == expected


GRID = np.linspace(0.0, 1.0, 201, dtype=np.float32)
PROBES = {  # every probe point goes through one jitted ease_all call
    "grid": GRID,
    "flipped": 1.0 - GRID,
    "ends": np.array([0.0, 1.0], np.float32),
    "near_ends": np.array([1e-6, 1.0 - 1e-6], np.float32),
    "outside": np.array([-0.5, 1.5], np.float32),
    "mid": np.array([0.5 - 1e-6, 0.5, 0.5 + 1e-6], np.float32),
    "textbook": np.array([0.25, 0.5, 1 / 2.75], np.float32),
    "progress": np.arange(1, T + 1, dtype=np.float32) / T,
}


@pytest.fixture(scope="module")
def eased():
    """{probe: {easing name: float32 values}} for the points in PROBES."""
    flat = np.asarray(jax.jit(ease_all)(jnp.asarray(np.concatenate(list(PROBES.values())))))  # [31, P]
    out, start = {}, 0
    for key, points in PROBES.items():
        out[key] = dict(zip(EASING_NAMES, flat[:, start : start + len(points)]))
        start += len(points)
    return out


def test_easing_endpoints_exact(eased):
    for name in EASING_NAMES:
        lo, hi = eased["ends"][name]
        assert lo.dtype == np.float32 and lo == 0.0 and hi == 1.0, name
        # the endpoint pinning hides no jump: each raw formula is continuous at both ends
        lo, hi = eased["near_ends"][name]
        assert abs(lo) < 2e-3 and abs(hi - 1.0) < 2e-3, name
        # outside [0, 1] the easings hold their end values
        np.testing.assert_array_equal(eased["outside"][name], [0.0, 1.0], err_msg=name)
    # eager (unjitted) evaluation pins the endpoints too
    np.testing.assert_array_equal(np.asarray(EASINGS[EASING_NAMES.index("expo-in")](jnp.array([0.0, 1.0]))), [0, 1])


def test_easing_shape_properties(eased):
    values, flipped, mids, book = eased["grid"], eased["flipped"], eased["mid"], eased["textbook"]
    np.testing.assert_allclose(values["linear"], GRID, atol=1e-7)
    for fam in FAMILIES:
        # out is in mirrored through (0.5, 0.5); in-out passes through (0.5, 0.5) continuously
        np.testing.assert_allclose(values[f"{fam}-out"], 1.0 - flipped[f"{fam}-in"], atol=2e-6, err_msg=fam)
        mid = mids[f"{fam}-in-out"]
        np.testing.assert_allclose(mid, 0.5, atol=2e-3, err_msg=fam)
        assert abs(mid[1] - 0.5) < 1e-6, fam
    for fam in ("quad", "cubic", "quart", "quint", "sine", "circ", "expo"):
        for way in ("in", "out", "in-out"):
            v = values[f"{fam}-{way}"]
            assert np.all(np.diff(v) >= 0) and v.min() >= 0 and v.max() <= 1, f"{fam}-{way}"
    # textbook values at p = 0.25, 0.5, 1 / 2.75
    np.testing.assert_allclose(book["quad-in"][1], 0.25, atol=1e-7)
    np.testing.assert_allclose(book["cubic-in-out"][0], 4 * 0.25**3, atol=1e-7)
    np.testing.assert_allclose(book["sine-out"][1], np.sin(np.pi / 4), atol=1e-6)
    np.testing.assert_allclose(book["expo-in"][1], 2.0**-5, atol=1e-7)
    np.testing.assert_allclose(book["bounce-out"][2], 1.0, atol=1e-6)
    assert values["back-in"].min() < -0.09 and values["elastic-out"].max() > 1.3  # overshoot


def test_decoded_easings_follow_spec_order(decoded, eased):
    """Quadrant 0 from mid-arena: path = cursor + (p, f_e(p)) with e in EASING_NAMES order."""
    _, path = decoded
    for e, name in enumerate(EASING_NAMES):
        a = encode_action(5 + 4 * e, 0)
        assert action_name(a).startswith(name + ", quadrant 0")
        np.testing.assert_allclose(path[1, a, :, 0], 3.0 + PROBES["progress"], atol=1e-6, err_msg=name)
        np.testing.assert_allclose(path[1, a, :, 1], 2.0 + eased["progress"][name], atol=1e-6, err_msg=name)


def test_decoded_shapes_and_obj(decoded):
    obj, path = decoded
    assert obj.dtype == np.int32 and path.dtype == np.float32
    assert path.shape == (len(CURSORS), N_ACTIONS, T, 2)
    np.testing.assert_array_equal(obj, np.broadcast_to(np.arange(N_ACTIONS) % 5, obj.shape))


def test_paths_inside_clip_box(decoded):
    _, path = decoded
    assert np.all(path >= np.asarray(CURSOR_LOW, np.float32)) and np.all(path <= np.asarray(CURSOR_HIGH, np.float32))


def _target_offsets():
    """Offset at p = 1 of every action, [645, 2], from the spec's table."""
    straight = {0: (0, 0), 1: (0, 1), 2: (0, -1), 3: (1, 0), 4: (-1, 0)}
    quadrant = {0: (1, 1), 1: (-1, -1), 2: (1, -1), 3: (-1, 1)}
    kind = np.arange(N_ACTIONS) // 5
    return np.array([straight[k] if k < 5 else quadrant[(k - 5) % 4] for k in kind], np.float32)


def test_last_point_is_clipped_target(decoded):
    _, path = decoded
    target = _clip(CURSORS[:, None, :] + _target_offsets()[None])
    np.testing.assert_array_equal(path[:, :, -1], target)


def test_paths_start_one_step_from_cursor(decoded):
    """With the reference's p = t / T the path starts exactly at the clipped cursor, and
    decode_action (p = (t + 1) / T) is that path advanced by one frame."""
    _, path = decoded
    p_ref = jnp.arange(T, dtype=jnp.float32) / T
    paths_at = jax.jit(jax.vmap(jax.vmap(action_path, in_axes=(0, None, None)), in_axes=(None, 0, None)))
    ref = np.asarray(paths_at(ACTIONS, jnp.asarray(CURSORS), p_ref))  # [C, 645, T, 2]
    np.testing.assert_array_equal(ref[:, :, 0], np.broadcast_to(_clip(CURSORS)[:, None], (len(CURSORS), N_ACTIONS, 2)))
    # same p values; two jitted graphs may round the last float32 bit differently
    np.testing.assert_allclose(path[:, :, :-1], ref[:, :, 1:], rtol=0, atol=1e-6)


def test_stay_keeps_cursor(decoded):
    _, path = decoded
    stay = path[:, 0:5]  # kind 0, every obj
    np.testing.assert_array_equal(stay, np.broadcast_to(_clip(CURSORS)[:, None, None, :], stay.shape))
    np.testing.assert_array_equal(stay[1], np.broadcast_to(CURSORS[1], stay[1].shape))  # in-box cursor


def test_straight_and_eased_paths_mid_arena(decoded):
    _, path = decoded
    mid = path[1]  # cursor (3, 2): no clipping anywhere
    p = np.arange(1, T + 1, dtype=np.float32) / T
    up = mid[encode_action(1, 2)]
    np.testing.assert_allclose(up, np.stack([np.full(T, 3.0), 2.0 + p], -1), atol=1e-6)
    left = mid[encode_action(4, 0)]
    np.testing.assert_allclose(left, np.stack([3.0 - p, np.full(T, 2.0)], -1), atol=1e-6)
    # cubic-in-out in quadrant 3 (-x, +y)
    a = encode_action(eased_kind("cubic-in-out", 3), 4)
    fy = np.where(p < 0.5, 4 * p**3, 1 - (-2 * p + 2) ** 3 / 2)
    np.testing.assert_allclose(mid[a], np.stack([3.0 - p, 2.0 + fy], -1), atol=1e-6)
    # the path is continuous enough: no easing jumps more than 0.4 m in one frame
    steps = np.linalg.norm(np.diff(mid, axis=1), axis=-1)
    assert steps.max() < 0.4


def test_other_frame_counts():
    obj, path = jax.jit(decode_action, static_argnums=2)(12, jnp.array([3.0, 2.0]), 10)
    assert int(obj) == 2 and path.shape == (10, 2)
    np.testing.assert_allclose(np.asarray(path[-1]), [3.0, 1.0])  # kind 2 = down
    np.testing.assert_allclose(np.asarray(path[0]), [3.0, 1.9], atol=1e-6)


def test_action_names():
    assert action_name(0) == "stay, no puck"
    assert action_name(6) == "up, puck 1"
    assert action_name(14) == "down, puck 4"
    assert action_name(19) == "right, puck 4"
    assert action_name(24) == "left, puck 4"
    assert action_name(25) == "linear, quadrant 0, no puck"
    assert action_name(618) == "bounce-out, quadrant 2, puck 3"
    assert action_name(encode_action(eased_kind("bounce-out", 2), 3)) == "bounce-out, quadrant 2, puck 3"
    assert action_name(644) == "bounce-in-out, quadrant 3, puck 4"
    assert len({action_name(a) for a in range(N_ACTIONS)}) == N_ACTIONS


def test_validation():
    assert validate_action(0) == 0 and validate_action(np.int64(644)) == 644
    for bad in (-1, 645, 10_000):
        with pytest.raises(ValueError, match="out of range"):
            validate_action(bad)
        with pytest.raises(ValueError):
            action_name(bad)
    for bad in (1.0, True, "3"):
        with pytest.raises(TypeError):
            validate_action(bad)
    with pytest.raises(ValueError):
        encode_action(129, 0)
    with pytest.raises(ValueError):
        eased_kind("bounce", 0)
    with pytest.raises(ValueError):
        eased_kind("linear", 4)

import json

import numpy as np
import pytest

from physim.conditions import (
    Condition,
    ConditionSet,
    draw_condition_arrays,
    draw_conditions,
    draw_reference,
    get_split,
    make_condition_set,
    reference_conditions,
)
from physim.hypotheses import draw_codes, small_space


@pytest.fixture(scope="module")
def reference(reference_dir):
    return json.loads((reference_dir / "conditions.json").read_text())


@pytest.fixture(scope="module")
def hypotheses(reference_dir):
    return json.loads((reference_dir / "hypotheses.json").read_text())


def _stack(rows, key, dtype=np.float64):
    return np.asarray([row[key] for row in rows], dtype)


def test_float64_draw_matches_json_exactly(reference):
    rng = np.random.RandomState(0)
    draw_codes(rng, 32, 32)  # the hypotheses come first from the same generator
    for split, n in (("train", 60), ("test", 20)):
        pos, vel, mass_index, force_index = draw_condition_arrays(rng, n)
        rows = reference[split]
        assert len(rows) == n
        np.testing.assert_array_equal(pos, _stack(rows, "pos"))  # float64, bit for bit
        np.testing.assert_array_equal(vel, _stack(rows, "vel"))
        np.testing.assert_array_equal(mass_index, _stack(rows, "mass_index", np.int64))
        np.testing.assert_array_equal(force_index, _stack(rows, "force_index", np.int64))


def test_draw_reference_float32(reference, hypotheses):
    space, train, test = draw_reference(0)
    np.testing.assert_array_equal(space.masses, np.asarray(hypotheses["masses"], np.float32))
    np.testing.assert_array_equal(space.forces, np.asarray(hypotheses["forces"], np.float32))
    for cs, rows in ((train, reference["train"]), (test, reference["test"])):
        assert isinstance(cs, ConditionSet) and len(cs) == len(rows)
        assert cs.pos.dtype == cs.vel.dtype == np.float32 and cs.mass_index.dtype == np.int32
        np.testing.assert_allclose(cs.pos, _stack(rows, "pos"), rtol=0, atol=1e-6)
        np.testing.assert_allclose(cs.vel, _stack(rows, "vel"), rtol=0, atol=1e-6)
        np.testing.assert_array_equal(cs.pos, _stack(rows, "pos").astype(np.float32))
        np.testing.assert_array_equal(cs.mass_index, _stack(rows, "mass_index", np.int64))
        np.testing.assert_array_equal(cs.force_index, _stack(rows, "force_index", np.int64))
        np.testing.assert_array_equal(cs.masses, _stack(rows, "masses", np.float32))
        np.testing.assert_array_equal(cs.forces, _stack(rows, "forces", np.float32))
        np.testing.assert_array_equal(cs.hypothesis_index(space), cs.mass_index * 32 + cs.force_index)


def test_start_positions_inside_arena():
    for cs in reference_conditions():
        assert np.all(cs.pos[..., 0] >= 0.45) and np.all(cs.pos[..., 0] <= 5.55)
        assert np.all(cs.pos[..., 1] >= 0.45) and np.all(cs.pos[..., 1] <= 3.55)
        assert np.all(np.abs(cs.vel) <= 2.0)


def test_get_split():
    train, test = get_split("train"), get_split("test")
    assert (len(train), len(test)) == (60, 20)
    ref_train, ref_test = reference_conditions()
    np.testing.assert_array_equal(train.pos, ref_train.pos)
    np.testing.assert_array_equal(test.vel, ref_test.vel)
    with pytest.raises(ValueError, match="unknown split"):
        get_split("validation")


def test_condition_access_and_index_validation():
    test = get_split("test")
    c = test.condition(19)
    assert isinstance(c, Condition)
    assert c.pos.shape == (4, 2) and c.vel.shape == (4, 2)
    np.testing.assert_array_equal(c.pos, test.pos[19])
    assert (c.mass_index, c.force_index) == (int(test.mass_index[19]), int(test.force_index[19]))
    for bad in (20, -1, 100):
        with pytest.raises(ValueError, match="out of range"):
            test.condition(bad)
    with pytest.raises(TypeError):
        test.condition(1.0)
    with pytest.raises(ValueError):
        Condition(np.zeros((4, 2)), np.zeros((4, 2)), -1, 0)
    with pytest.raises(ValueError):
        Condition(np.zeros((3, 2)), np.zeros((4, 2)), 0, 0)


def test_make_condition_set_validates_indices():
    space = small_space(2, 3)
    pos = np.zeros((2, 4, 2))
    cs = make_condition_set(pos, pos, [1, 0], [2, 0], space)
    np.testing.assert_array_equal(cs.masses[0], space.masses[1])
    np.testing.assert_array_equal(cs.forces[0], space.forces[2])
    with pytest.raises(ValueError, match="mass_index"):
        make_condition_set(pos, pos, [2, 0], [0, 0], space)
    with pytest.raises(ValueError, match="force_index"):
        make_condition_set(pos, pos, [0, 0], [0, -1], space)
    with pytest.raises(ValueError):
        make_condition_set(np.zeros((3, 4, 2)), pos, [0, 0], [0, 0], space)


def test_drawn_conditions_follow_the_recipe_and_miss_the_reference():
    """draw_conditions: the reference recipe from another generator, truths inside the space,
    reproducible, and none of its start states is a reference condition."""
    space = small_space(3, 5)
    cs = draw_conditions(200, space)
    assert len(cs) == 200
    pos, vel, mi, fi = draw_condition_arrays(np.random.RandomState(1), 200, 3, 5)
    np.testing.assert_array_equal(cs.pos, pos.astype(np.float32))
    np.testing.assert_array_equal(cs.force_index, fi)
    assert mi.max() < 3 and fi.max() < 5 and len(set(mi)) == 3 and len(set(fi)) == 5
    np.testing.assert_array_equal(cs.masses, space.masses[mi])
    assert np.all(cs.pos >= 0.45) and np.all(cs.pos <= 5.55) and np.all(np.abs(cs.vel) <= 2)
    np.testing.assert_array_equal(draw_conditions(200, space).vel, cs.vel)
    assert not np.array_equal(draw_conditions(200, space, seed=2).pos, cs.pos)
    for ref in reference_conditions():
        same = np.all(np.isclose(cs.pos[:, None], ref.pos[None]), axis=(2, 3))
        assert not same.any()
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="int >= 1"):
            draw_conditions(bad, space)

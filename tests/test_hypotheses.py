import json

import numpy as np
import pytest

from physim.hypotheses import (
    HypothesisSpace,
    code_from_forces,
    code_from_mass,
    draw_codes,
    forces_from_code,
    full_space,
    mass_from_code,
    reference_space,
    small_space,
)


@pytest.fixture(scope="module")
def reference(reference_dir):
    return json.loads((reference_dir / "hypotheses.json").read_text())


def test_reference_codes_match(reference):
    mass_codes, force_codes = draw_codes(np.random.RandomState(0), 32, 32)
    assert mass_codes.tolist() == reference["mass_codes"]
    assert force_codes.tolist() == reference["force_codes"]


def test_reference_space_matches_json(reference):
    space = reference_space()
    assert space.masses.dtype == np.float32 and space.forces.dtype == np.float32
    assert space.masses.shape == (32, 4) and space.forces.shape == (32, 4, 4) and space.size == 1024
    np.testing.assert_array_equal(space.masses, np.asarray(reference["masses"], np.float32))
    np.testing.assert_array_equal(space.forces, np.asarray(reference["forces"], np.float32))
    assert space.mass_codes.tolist() == reference["mass_codes"]
    assert space.force_codes.tolist() == reference["force_codes"]


def test_code_decoding_examples():
    # 22 = 0*27 + 2*9 + 1*3 + 1 -> digits 0 2 1 1 -> masses 1 3 2 2
    np.testing.assert_array_equal(mass_from_code(22), [1, 3, 2, 2])
    # 614 -> digits 2 1 1 2 0 2 -> 3 0 0 3 -3 3 at [1,0] [2,0] [2,1] [3,0] [3,1] [3,2]
    expected = np.zeros((4, 4), np.float32)
    for (i, j), v in zip([(1, 0), (2, 0), (2, 1), (3, 0), (3, 1), (3, 2)], [3, 0, 0, 3, -3, 3]):
        expected[i, j] = expected[j, i] = v
    np.testing.assert_array_equal(forces_from_code(614), expected)
    np.testing.assert_array_equal(forces_from_code(0), -3 * (1 - np.eye(4)))
    np.testing.assert_array_equal(forces_from_code(364), np.zeros((4, 4)))  # all digits 1


def test_codes_vectorised_and_invertible():
    codes = np.arange(729).reshape(27, 27)
    forces = forces_from_code(codes)
    assert forces.shape == (27, 27, 4, 4) and forces.dtype == np.float32
    np.testing.assert_array_equal(forces, np.swapaxes(forces, -1, -2))
    np.testing.assert_array_equal(np.diagonal(forces, axis1=-2, axis2=-1), 0)
    assert set(np.unique(forces)) == {-3.0, 0.0, 3.0}
    np.testing.assert_array_equal(code_from_forces(forces), codes)
    masses = mass_from_code(np.arange(81))
    assert masses.shape == (81, 4) and set(np.unique(masses)) == {1.0, 2.0, 3.0}
    assert len(np.unique(masses, axis=0)) == 81
    np.testing.assert_array_equal(code_from_mass(masses), np.arange(81))


def test_full_space():
    space = full_space()
    assert (space.n_masses, space.n_forces, space.size) == (81, 729, 81 * 729)
    np.testing.assert_array_equal(space.mass_codes, np.arange(81))
    np.testing.assert_array_equal(space.force_codes, np.arange(729))


def test_flat_index_convention():
    space = small_space(3, 5, seed=1)
    flat_m, flat_f = space.flat()
    assert flat_m.shape == (15, 4) and flat_f.shape == (15, 4, 4)
    for h in range(space.size):
        i, j = space.split_index(h)
        assert space.flat_index(i, j) == h == i * 5 + j
        np.testing.assert_array_equal(flat_m[h], space.masses[i])
        np.testing.assert_array_equal(flat_f[h], space.forces[j])


def test_small_space_deterministic_and_consistent():
    a, b = small_space(4, 6, seed=3), small_space(4, 6, seed=3)
    np.testing.assert_array_equal(a.masses, b.masses)
    np.testing.assert_array_equal(a.forces, b.forces)
    assert a.size == 24
    assert len(set(a.mass_codes.tolist())) == 4 and len(set(a.force_codes.tolist())) == 6
    ref, same = reference_space(), small_space(32, 32, seed=0)
    np.testing.assert_array_equal(ref.masses, same.masses)
    np.testing.assert_array_equal(ref.forces, same.forces)


def test_arrays_read_only():
    space = small_space(2, 2)
    with pytest.raises(ValueError):
        space.masses[0, 0] = 5.0
    with pytest.raises(AttributeError):
        space.masses = np.ones((2, 4))


@pytest.mark.parametrize(
    "call",
    [
        lambda: mass_from_code(81),
        lambda: mass_from_code([-1, 3]),
        lambda: forces_from_code(729),
        lambda: small_space(0, 3),
        lambda: small_space(3, 730),
        lambda: HypothesisSpace(masses=np.ones((2, 3)), forces=np.zeros((1, 4, 4))),
        lambda: HypothesisSpace(masses=np.ones((2, 4)), forces=np.zeros((0, 4, 4))),
        lambda: code_from_mass([[1, 2, 4, 1]]),
        lambda: code_from_forces(np.ones((4, 4))),
    ],
)
def test_invalid_inputs_raise(call):
    with pytest.raises(ValueError):
        call()


def test_non_integer_codes_raise():
    with pytest.raises(TypeError):
        mass_from_code(1.5)

"""The contact model of issue 14: normal force bounds, soft fingers, torques, capacity.

Grasp fields and their checks, pickling and the grasp frame; results (torques, margins,
certify); the Clarabel solver of the full model against an independent formulation;
wrench_capacity against Clarabel's direct capacity problem.
"""

import pickle

import numpy as np
import pytest

from flrs_core import FLRSInputError, Grasp

FOUR = dict(
    positions=np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]]),
    normals=np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0], [0, 1.0, 0]]),
)
MODEL_FIELDS = ("min_normal_force", "max_normal_force", "torsional_friction")


# ----------------------------------------------------------------------------------
# Grasp fields
# ----------------------------------------------------------------------------------
def test_defaults_are_todays_model_and_read_only():
    g = Grasp(**FOUR)
    np.testing.assert_array_equal(g.min_normal_force, np.zeros(4))
    np.testing.assert_array_equal(g.max_normal_force, np.full(4, np.inf))
    np.testing.assert_array_equal(g.torsional_friction, np.zeros(4))
    assert not g.has_force_bounds and not g.has_soft_contacts
    assert g.model_options() == {}
    for name in MODEL_FIELDS:
        a = getattr(g, name)
        assert a.dtype == np.float64 and a.shape == (4,)
        with pytest.raises(ValueError):
            a[0] = 1.0
        with pytest.raises(ValueError):
            a.setflags(write=True)  # (shared defaults: nobody may make them writable)


@pytest.mark.parametrize("as_lists", [False, True])
def test_scalar_and_per_contact_values_are_stored_as_arrays(as_lists):
    P, N = FOUR["positions"], FOUR["normals"]
    if as_lists:  # the checked construction path (not the compiled accept pass)
        P, N = P.tolist(), N.tolist()
    g = Grasp(
        P, N, 0.5, min_normal_force=0.5, max_normal_force=[3, 4, np.inf, 5], torsional_friction=0.01
    )
    np.testing.assert_array_equal(g.min_normal_force, np.full(4, 0.5))
    np.testing.assert_array_equal(g.max_normal_force, [3, 4, np.inf, 5])
    np.testing.assert_array_equal(g.torsional_friction, np.full(4, 0.01))
    assert g.has_force_bounds and g.has_soft_contacts
    assert not g.max_normal_force.flags.writeable
    h = Grasp(**FOUR, max_normal_force=np.inf)  # explicit defaults: still today's model
    assert not h.has_force_bounds and not h.has_soft_contacts


def test_inputs_are_copied():
    hi = np.array([1.0, 2.0, 3.0, 4.0])
    g = Grasp(**FOUR, max_normal_force=hi)
    hi[0] = 100.0
    assert g.max_normal_force[0] == 1.0


BAD = [
    ("min_normal_force", [0, -1.0, 0, 0], "contact 1"),
    ("min_normal_force", [0, 0, np.nan, 0], "contact 2"),
    ("min_normal_force", [0, 0, 0, np.inf], "contact 3"),
    ("min_normal_force", -0.5, "contact 0"),
    ("max_normal_force", [1, 1, -2.0, 1], "contact 2"),
    ("max_normal_force", [1, np.nan, 1, 1], "contact 1"),
    ("max_normal_force", -np.inf, "contact 0"),
    ("max_normal_force", [1, 1, 1, 1e60], "contact 3"),
    ("torsional_friction", [0, 0, 0, -0.01], "contact 3"),
    ("torsional_friction", [np.nan, 0, 0, 0], "contact 0"),
    ("torsional_friction", np.inf, "contact 0"),
    ("max_normal_force", [1, 2], "shape (4,)"),
    ("torsional_friction", "soft", "string"),
    ("min_normal_force", [True, False, True, False], "booleans"),
]


@pytest.mark.parametrize("field,value,says", BAD)
@pytest.mark.parametrize("as_lists", [False, True])
def test_bad_values_name_the_field_and_contact(field, value, says, as_lists):
    P, N = FOUR["positions"], FOUR["normals"]
    if as_lists:
        P, N = P.tolist(), N.tolist()
    with pytest.raises(FLRSInputError) as e:
        Grasp(P, N, **{field: value})
    assert e.value.argument == field
    assert field in str(e.value) and says in str(e.value)


def test_minimum_above_maximum_names_the_contact():
    with pytest.raises(FLRSInputError, match=r"min_normal_force.*contact 2.*above"):
        Grasp(**FOUR, min_normal_force=[1, 1, 3, 1], max_normal_force=[2, 2, 2, 2])
    g = Grasp(**FOUR, min_normal_force=2.0, max_normal_force=2.0)  # equal is allowed
    assert g.has_force_bounds


def test_bidirectional_contacts_take_no_minimum_and_no_torsion():
    b = np.array([False, True, False, False])
    with pytest.raises(FLRSInputError, match=r"min_normal_force.*contact 1.*bi-directional"):
        Grasp(**FOUR, bidirectional=b, min_normal_force=1.0)
    with pytest.raises(FLRSInputError, match=r"torsional_friction.*contact 1.*bi-directional"):
        Grasp(**FOUR, bidirectional=b, torsional_friction=[0.1, 0.1, 0, 0])
    g = Grasp(
        **FOUR,
        bidirectional=b,
        min_normal_force=[1, 0, 1, 1],
        max_normal_force=[5, 3, 5, 5],
        torsional_friction=[0.1, 0, 0, 0.1],
    )
    assert g.max_normal_force[1] == 3.0  # (it bounds the force magnitude there)


def test_pickle_with_engagement_and_repr_carry_the_model():
    g = Grasp(
        **FOUR,
        min_normal_force=[0.1, 0.2, 0.3, 0.4],
        max_normal_force=[1, 2, np.inf, 4],
        torsional_friction=[0.01, 0, 0.02, 0],
    )
    for h in (pickle.loads(pickle.dumps(g)), g.with_engagement([1, 0.5, 1, 1])):
        for name in MODEL_FIELDS:
            np.testing.assert_array_equal(getattr(h, name), getattr(g, name))
            assert not getattr(h, name).flags.writeable
        assert h.has_force_bounds and h.has_soft_contacts
    text = repr(g)
    assert "max_normal_force=[ 1.  2. inf  4.]" in text and "torsional_friction" in text
    assert "torsional_friction" not in repr(Grasp(**FOUR))
    d = pickle.loads(pickle.dumps(Grasp(**FOUR)))
    assert not d.has_force_bounds and np.all(d.max_normal_force == np.inf)
    rebuilt = Grasp(g.positions, g.normals, g.friction, **g.model_options())
    np.testing.assert_array_equal(rebuilt.torsional_friction, g.torsional_friction)


def test_old_pickles_without_the_model_still_load():
    from flrs_core.grasp import _restore_grasp

    g = Grasp(**FOUR)
    old = _restore_grasp(g.positions, g.normals, g.friction, g.engagement, g.bidirectional, g.scale)
    assert not old.has_force_bounds and np.all(old.torsional_friction == 0.0)


def test_grasp_frame_measures_torsional_friction_in_its_length():
    gamma = np.array([0.01, 0.02, 0.0, 0.04])
    for scale in (1.0, 1e3, 1e-3):
        g = Grasp(
            FOUR["positions"] * scale + 7.0, FOUR["normals"], torsional_friction=gamma * scale
        )
        fr = g.frame
        # a length: divided by the frame's unit L (a power of two: exactly)
        np.testing.assert_array_equal(fr.torsional_friction, gamma * scale / fr.length)
        # the same grasp scaled: the same numbers relative to the grasp's size
        np.testing.assert_allclose(fr.torsional_friction * fr.length / fr.size, gamma, rtol=1e-11)
        assert not fr.torsional_friction.flags.writeable

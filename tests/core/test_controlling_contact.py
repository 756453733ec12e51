"""Step 7: the controlling contact L, and its ties, in the compiled kernel and the definition.

Mirror contacts of the seed's symmetric spheres tie in exact arithmetic; MATLAB's strict
``>`` then keeps the first index.  In floating point their ``dF_i . er_i`` differ in the
last bits, and which one is larger depends on the order of the operations: the 3-contact
sphere at 90 deg ended at ||F|| = 0.912 N instead of 0.937 N that way.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flrs_core import SEED_GRASPS, Grasp, solve
from flrs_core import flrs as F


def planar(deg):
    t = math.radians(deg)
    return np.array([math.cos(t), math.sin(t), 0, 0, 0, 0])


def products(grasp, ref, k):
    """dF_i . er_i of update k of a reference run (all contacts engaged)."""
    dF = F.internal_force_increment(grasp, ref["weights"][k])
    return np.array([F._dot(dF[i], ref["errors"][k][i]) for i in range(grasp.m)])


@pytest.mark.parametrize("m, deg, norm", [(3, 90, 0.93663), (4, 270, 1.81896)])
def test_rounding_ties_go_to_the_first_contact_in_kernel_and_reference(m, deg, norm):
    g, Q = SEED_GRASPS[m], planar(deg)
    ref = F.reference_iteration(g, Q)
    r = solve(g, Q, history=True)
    assert r.converged and ref["reason"] == "converged"
    assert r.history["controlling"].tolist() == ref["controlling"].tolist()
    np.testing.assert_allclose(r.forces, ref["forces"][-1], rtol=0, atol=1e-12)
    assert r.force_norm == pytest.approx(norm, abs=1e-5)
    ties = 0
    for k, L in enumerate(ref["controlling"]):
        v = products(g, ref, k)
        near = np.flatnonzero(v >= v.max() * (1.0 - 1e-12))
        assert L == near[0], (k, v)
        ties += near.size > 1 and len(set(v[near])) > 1  # tied only up to rounding
    assert ties >= 1  # the case really holds a rounding tie


def test_exact_and_rounding_ties_pick_the_first_index():
    dF = np.eye(3)
    assert F.controlling_contact(dF, 0.5 * np.eye(3)) == 0  # exact three-way tie
    er = 0.5 * np.eye(3)
    er[2, 2] *= 1.0 + 4e-16  # larger by rounding only
    assert F.controlling_contact(dF, er) == 0
    er[1, 1] = 0.1  # the tie is between contacts 0 and 2
    assert F.controlling_contact(dF, er) == 0
    er[2, 2] = 0.5 * (1.0 + 1e-9)  # a real lead still wins
    assert F.controlling_contact(dF, er) == 2
    er[0, 0] = -1.0  # no longer a candidate: the later of the two ties wins
    er[1, 1] = er[2, 2] = 0.5
    assert F.controlling_contact(dF, er) == 1


def test_kernel_exact_mirror_tie_picks_the_first_contact():
    # Two opposed contacts and a wrench along their common tangent: the problem is mirror
    # symmetric, both contacts have the same dF_i . er_i on every update.
    g = Grasp([[1.0, 0, 0], [-1.0, 0, 0]], [[-1.0, 0, 0], [1.0, 0, 0]], 0.4)
    Q = np.array([0.0, 1.0, 0, 0, 0, 0])
    r = solve(g, Q, history=True)
    ref = F.reference_iteration(g, Q)
    assert r.converged and r.iterations >= 1
    assert r.history["controlling"].tolist() == ref["controlling"].tolist() == [0] * r.iterations
    for k in range(ref["iterations"]):
        v = products(g, ref, k)
        assert v[0] == v[1] > 0.0

"""FLRS on a new grasp through the public call (issue #15): ``solve(Grasp(P, N, mu), Q)``
makes the grasp's FLRS inputs and solves in one compiled call
(``_flrs_kernel.flrs_new_grasp``) through the Solvers shared by every grasp
(``solver._flrs_default``).  Every answer must be the one of the two-call path
(``_Prepared`` then ``flrs_solve``, as a Solver of its own runs it), bit for bit, and the
inputs it keeps must be those ``_Prepared`` makes."""

from __future__ import annotations

import numpy as np
import pytest

from flrs_core import FLRSInputError, Grasp, Solver, Status, solve, solve_batch
from flrs_core import _flrs_driver as D
from flrs_core.random_grasps import random_instances


def _assert_same_result(a, b):
    assert a.status is b.status and a.message == b.message and a.method == b.method
    assert a.iterations == b.iterations and a.requested_method == b.requested_method
    np.testing.assert_array_equal(a.forces, b.forces)
    np.testing.assert_array_equal(a.friction_margin, b.friction_margin)
    assert a.residual == b.residual or (np.isnan(a.residual) and np.isnan(b.residual))
    assert a.c_max == b.c_max or (a.c_max is None and b.c_max is None)
    assert a.fallbacks == b.fallbacks
    if a.certificate is None:
        assert b.certificate is None
    else:
        np.testing.assert_array_equal(a.certificate, b.certificate)


def _instances(m, count=40, seed=3):
    return random_instances(seed, m, count, one_sided_fraction=0.4)


def _fresh(g: Grasp, **model) -> Grasp:
    return Grasp(
        np.array(g.positions),
        np.array(g.normals),
        np.array(g.friction),
        engagement=np.array(g.engagement),
        bidirectional=np.array(g.bidirectional),
        **model,
    )


@pytest.mark.parametrize("m", [3, 5, 8])
@pytest.mark.parametrize("method", ["flrs", "auto"])
def test_new_grasp_matches_a_solver_of_its_own(m, method):
    statuses = set()
    for inst in _instances(m):
        g = _fresh(inst.grasp)
        assert g._cache is None
        r = solve(g, inst.wrench, method=method)
        _assert_same_result(r, Solver(_fresh(inst.grasp), method).solve(inst.wrench))
        # the kept inputs are _Prepared's, bit for bit
        kept = g._cache["flrs_inputs"]
        ref = D._Prepared(_fresh(inst.grasp))
        np.testing.assert_array_equal(kept.geo, ref.geo)
        np.testing.assert_array_equal(kept.rng, ref.rng)
        assert not kept.geo.flags.writeable and not kept.rng.flags.writeable
        assert kept.bounded == ref.bounded and kept.m == ref.m
        # the next solve on the same grasp uses them, and answers the same
        _assert_same_result(solve(g, inst.wrench, method=method), r)
        statuses.add(r.status)
    assert Status.CONVERGED in statuses and len(statuses) > 1


def test_new_grasp_with_bounds_engagement_and_bidirectional():
    rng = np.random.default_rng(4)
    for inst in _instances(5, count=30, seed=9):
        s = np.where(rng.uniform(size=5) < 0.2, 0.0, rng.uniform(0.3, 1.0, 5))
        b = rng.uniform(size=5) < 0.2
        g0 = inst.grasp
        model = dict(min_normal_force=np.where(b, 0.0, 0.02), max_normal_force=4.0)
        make = lambda: Grasp(  # noqa: E731
            g0.positions, g0.normals, g0.friction, engagement=s, bidirectional=b, **model
        )
        _assert_same_result(solve(make(), inst.wrench), Solver(make(), "flrs").solve(inst.wrench))
        _assert_same_result(
            solve(make(), inst.wrench, method="auto"), Solver(make(), "auto").solve(inst.wrench)
        )


def test_batch_on_a_new_grasp_and_after_a_solve():
    inst = _instances(4, count=6)
    Qs = np.array([x.wrench for x in inst])
    g = _fresh(inst[0].grasp)
    b = solve_batch(g, Qs)
    ref = Solver(_fresh(inst[0].grasp), "flrs").solve_batch(Qs)
    np.testing.assert_array_equal(b.forces, ref.forces)
    assert b.messages == ref.messages and list(b.status) == list(ref.status)
    g2 = _fresh(inst[0].grasp)
    solve(g2, Qs[0])
    b2 = solve_batch(g2, Qs, method="auto")
    ref2 = Solver(_fresh(inst[0].grasp), "auto").solve_batch(Qs)
    np.testing.assert_array_equal(b2.forces, ref2.forces)
    assert b2.messages == ref2.messages


def test_wrench_layouts_and_bad_wrenches():
    inst = _instances(4, count=1)[0]
    g = _fresh(inst.grasp)
    ref = Solver(_fresh(inst.grasp), "flrs").solve(inst.wrench)
    _assert_same_result(solve(_fresh(inst.grasp), inst.wrench.tolist()), ref)
    ro = inst.wrench.copy()
    ro.setflags(write=False)
    _assert_same_result(solve(_fresh(inst.grasp), ro), ref)
    _assert_same_result(solve(_fresh(inst.grasp), np.repeat(inst.wrench, 2)[::2]), ref)
    with pytest.raises(FLRSInputError, match="wrench"):
        solve(g, [0.0, 1.0, np.nan, 0, 0, 0])
    with pytest.raises(FLRSInputError, match="wrench"):
        solve(_fresh(inst.grasp), np.array([0.0, 1e51, 0, 0, 0, 0]))


def test_soft_fingers_refused_or_routed_and_non_grasps_refused():
    inst = _instances(4, count=1)[0]
    g = _fresh(inst.grasp, torsional_friction=0.01)
    with pytest.raises(FLRSInputError, match="soft-finger"):
        solve(g, inst.wrench)
    with pytest.raises(FLRSInputError, match="soft-finger"):
        solve_batch(g, inst.wrench[None, :])
    r = solve(g, inst.wrench, method="auto")
    assert r.message.startswith(D.MODEL_SKIP)
    _assert_same_result(
        r, Solver(_fresh(inst.grasp, torsional_friction=0.01), "auto").solve(inst.wrench)
    )
    with pytest.raises(FLRSInputError, match="expected a flrs_core.Grasp"):
        solve("grasp", inst.wrench)
    with pytest.raises(FLRSInputError, match="expected a flrs_core.Grasp"):
        solve_batch(None, inst.wrench[None, :], method="auto")

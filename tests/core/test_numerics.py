"""Issue #12: answers that do not depend on the origin, the grasp's size or the path.

The reproducers of the issue's findings, one test (or a few) each, and the limits that
close them.  The frame-invariance property tests and the independent checker live in
``test_grasp_frame.py``.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

import flrs_core
from flrs_core import SEED_GRASPS, FLRSInputError, Grasp, certify, exact, solve, solve_batch
from flrs_core import _validation as v

Q1 = np.array([1.0, 0.5, 0.0, 0.0, 0.0, 0.0])


def _ring(m, radius=1.0, mu=0.5):
    ang = np.linspace(0.0, 2.0 * np.pi, m, endpoint=False)
    P = radius * np.column_stack([np.cos(ang), np.sin(ang), 0.3 * np.sin(3.0 * ang)])
    return Grasp(P, -P, mu)


# --------------------------------------------------------------------------------------
# 1. an invalid `converged`: cone_shift without an upper bound
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "call",
    [
        lambda g, q, c: solve(g, q, method="optimal", cone_shift=c),
        lambda g, q, c: solve(g, q, method="clarabel", cone_shift=c),
        lambda g, q, c: solve_batch(g, q[None, :], method="optimal", cone_shift=c),
        lambda g, q, c: solve(
            g, q, method="auto", max_iterations=0, fallback_options={"cone_shift": c}
        ),
        lambda g, q, c: solve_batch(
            g, q[None, :], method="auto", max_iterations=0, fallback_options={"cone_shift": c}
        ),
        lambda g, q, c: exact.certificate_quality(g, q, np.ones(6), c),
    ],
)
@pytest.mark.parametrize("shift", [1e308, 1.0001e50, float("inf")])
def test_cone_shift_beyond_its_limit_is_refused_on_every_path(call, shift):
    with pytest.raises(FLRSInputError, match="cone_shift"):
        call(SEED_GRASPS[3], Q1, shift)


@pytest.mark.parametrize("name", ["convergence_offset", "stability_offset"])
def test_flrs_offsets_beyond_their_limit_are_refused(name):
    with pytest.raises(FLRSInputError, match=name):
        solve(SEED_GRASPS[3], Q1, **{name: 1e308})
    r = solve(SEED_GRASPS[3], Q1, **{name: v.MAGNITUDE_LIMIT})  # at the limit: answered
    assert not r.converged or certify(SEED_GRASPS[3], Q1, r.forces)[0]


@pytest.mark.parametrize("shift", [0.0, 0.05, 1.0, 1e20, v.MAGNITUDE_LIMIT])
def test_every_converged_answer_passes_certify_up_to_the_shift_limit(shift):
    g = SEED_GRASPS[3]
    for r in (
        solve(g, Q1, method="optimal", cone_shift=shift),
        solve(g, Q1, method="clarabel", cone_shift=shift),
        solve(g, Q1, method="auto", max_iterations=0, fallback_options={"cone_shift": shift}),
    ):
        assert np.all(np.isfinite(r.forces))
        if r.converged:
            assert certify(g, Q1, r.forces)[0], r.message
    Qs = np.vstack([Q1, -Q1, np.zeros(6)])
    b = solve_batch(g, Qs, method="optimal", cone_shift=shift)
    for j in np.flatnonzero(b.converged):
        assert certify(g, Qs[j], b.forces[j])[0]


def test_kernel_never_reports_forces_that_overflow_as_converged():
    """Past the Python checks (the kernel called directly with a 1e308 shift): the
    scaled problem is solved, but forces that overflow when scaled back are no answer."""
    from flrs_core import _model_layout as layout
    from flrs_core import _result_pages as pages

    g = SEED_GRASPS[3]
    data = exact.kernel_inputs(g)
    page = exact._new_page(data.model)
    code, it, res, k = pages.dual_newton()(page[0], Q1.copy(), np.empty(0), 1e308, 50, 1e-12)
    assert code != layout.CODE_CONVERGED


# --------------------------------------------------------------------------------------
# 2. history memory
# --------------------------------------------------------------------------------------
def test_history_memory_is_bounded_with_a_clear_error():
    g = _ring(100)
    with pytest.raises(FLRSInputError, match="history.*MiB"):
        solve(g, Q1, history=True, max_iterations=10**6)
    with pytest.raises(FLRSInputError, match="history"):
        solve(g, Q1, method="auto", history=True, max_iterations=10**6)
    r = solve(g, Q1, history=True, max_iterations=100)  # 100 iterations: a few MB, fine
    assert r.history["forces"].shape[1:] == (100, 3)
    r = solve(SEED_GRASPS[3], Q1, history=True, max_iterations=10**5)  # small m: allowed
    assert r.converged and r.history["forces"].shape[0] == r.iterations + 1


# --------------------------------------------------------------------------------------
# 8. masked arrays refused for every argument
# --------------------------------------------------------------------------------------
def test_masked_arrays_are_refused_for_every_grasp_argument():
    g = SEED_GRASPS[3]
    P, N, mu = np.array(g.positions), np.array(g.normals), np.array(g.friction)

    def masked(a):  # the first entry masked
        return np.ma.masked_array(a, mask=np.arange(np.size(a)).reshape(np.shape(a)) == 0)

    with pytest.raises(FLRSInputError, match="bidirectional.*masked"):
        Grasp(P, N, mu, bidirectional=masked(np.array([False, True, False])))
    with pytest.raises(FLRSInputError, match="friction.*masked"):
        Grasp(P, N, np.ma.masked_array(0.4, mask=True))
    for name, value in (("positions", masked(P)), ("normals", masked(N)), ("friction", masked(mu))):
        args = {"positions": P, "normals": N, "friction": mu, name: value}
        with pytest.raises(FLRSInputError, match=f"{name}.*masked"):
            Grasp(args["positions"], args["normals"], args["friction"])
    with pytest.raises(FLRSInputError, match="engagement.*masked"):
        Grasp(P, N, mu, engagement=masked(np.ones(3)))
    # a masked array without masked entries is just its values
    ok = Grasp(P, N, mu, bidirectional=np.ma.masked_array([False, True, False], mask=False))
    assert ok.bidirectional.tolist() == [False, True, False]


def test_masked_arrays_are_refused_for_wrenches_and_options():
    g = SEED_GRASPS[3]
    mq = np.ma.masked_array(Q1, mask=[1, 0, 0, 0, 0, 0])
    for method in flrs_core.METHODS:
        with pytest.raises(FLRSInputError, match="wrench.*masked"):
            solve(g, mq, method=method)
        with pytest.raises(FLRSInputError, match="wrenches.*masked"):
            solve_batch(g, mq[None, :], method=method)
    with pytest.raises(FLRSInputError, match="weights.*masked"):
        solve(g, Q1, method="optimal", weights=np.ma.masked_array(np.ones(3), mask=[0, 1, 0]))
    with pytest.raises(FLRSInputError, match="warm_start.*masked"):
        solve(
            g, Q1, method="optimal", warm_start=np.ma.masked_array(np.zeros(6), mask=[1] + [0] * 5)
        )
    with pytest.raises(FLRSInputError, match="input_centers.*masked"):
        solve(
            g,
            Q1,
            input_centers=np.ma.masked_array(flrs_core.flrs.INPUT_CENTERS, mask=[1] + [0] * 6),
        )


# --------------------------------------------------------------------------------------
# 7. solve_batch identical to looped solve, every method and path
# --------------------------------------------------------------------------------------
def _twins(grasp):
    """Two new grasps with the same numbers (each has its own caches and solver state)."""
    return copy.deepcopy(grasp), copy.deepcopy(grasp)


def _assert_rows_equal(b, results):
    for j, r in enumerate(results):
        np.testing.assert_array_equal(b.forces[j], r.forces)
        np.testing.assert_array_equal(b.friction_margin[j], r.friction_margin)
        assert b.status[j] == r.status.value and b.method[j] == r.method
        assert b.messages[j] == r.message and b.iterations[j] == r.iterations
        assert b.residual[j] == r.residual and b.fallbacks[j] == r.fallbacks
        np.testing.assert_array_equal(
            b.certificates[j], 0.0 if r.certificate is None else r.certificate
        )
        if r.dual is None:
            assert np.isnan(b.duals[j]).all()
        else:
            np.testing.assert_array_equal(b.duals[j], r.dual)


@pytest.mark.parametrize(
    "method, opts",
    [
        ("flrs", {}),
        ("optimal", {}),
        ("optimal", {"max_iterations": 0}),  # every row answered by the fallback
        ("optimal", {"max_iterations": 2, "cone_shift": 0.05}),
        ("optimal", {"weights": np.array([1.0, 2.0, 0.5, 1.5])}),
        ("optimal", {"warm_start": "previous"}),  # the control loop's warm start
        ("clarabel", {}),
        ("auto", {}),
        ("auto", {"max_iterations": 0, "fallback_options": {"max_iterations": 0}}),
    ],
)
def test_batch_rows_equal_looped_solves(method, opts):
    from flrs_core.random_grasps import random_instances

    rng = np.random.default_rng(7)
    for inst in random_instances(seed=12, m=4, count=6):
        gA, gB = _twins(inst.grasp)
        Qs = np.vstack([inst.wrench, -inst.wrench, rng.uniform(-1, 1, (3, 6)), np.zeros(6)])
        o = dict(opts)
        if o.get("warm_start") == "previous":
            # both twins solved the same wrench just before: the warm start is the
            # previous answer, whose evaluation the kernel may reuse
            rA = solve(gA, inst.wrench, method="optimal")
            rB = solve(gB, inst.wrench, method="optimal")
            b = solve_batch(gA, Qs, method=method, **dict(o, warm_start=rA))
            loop = [solve(gB, q, method=method, **dict(o, warm_start=rB)) for q in Qs]
        else:
            b = solve_batch(gA, Qs, method=method, **o)
            loop = [solve(gB, q, method=method, **o) for q in Qs]
        _assert_rows_equal(b, loop)
        # and on the same grasp object, batch after loop (solver state carried over)
        _assert_rows_equal(
            solve_batch(gB, Qs, method=method, **{k: x for k, x in o.items() if k != "warm_start"}),
            [
                solve(gA, q, method=method, **{k: x for k, x in o.items() if k != "warm_start"})
                for q in Qs
            ],
        )

"""Public API: input checking, methods, batch == k x solve, certification, caching."""

from __future__ import annotations

import gc
import math
import sys
import types
import weakref

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import flrs_core
import flrs_core.frame
from flrs_core import (
    SEED_GRASPS,
    FLRSInputError,
    Grasp,
    SolveResult,
    Status,
    api,
    certify,
    solve,
    solve_batch,
)
from flrs_core import _kernel as K
from flrs_core.result import friction_margin, wrench_residual

PLANAR = np.array(
    [[math.cos(i * math.pi / 36), math.sin(i * math.pi / 36), 0, 0, 0, 0] for i in range(1, 73)]
)
G3 = SEED_GRASPS[3]
Q = np.array([1.0, 0.5, 0.0, 0.0, 0.0, 0.0])


def two_contact(**kw):
    return Grasp([[1.0, 0, 0], [-1.0, 0, 0]], [[-1.0, 0, 0], [1.0, 0, 0]], 0.4, **kw)


# --------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "wrench",
    [
        [1, 0, 0, 0, 0, float("nan")],
        np.array([1, 0, 0, np.inf, 0, 0]),
        np.array([1.0, 0, 0, 0, 0, -np.inf]),
        np.zeros(5),
        np.zeros(7),
        np.zeros((6, 1)),
        np.zeros((1, 6)),
        [],
        "100000",
        ["a"] * 6,
        [True] * 6,
        np.ones(6, dtype=bool),
        [1, 2, [3], 4, 5, 6],
        np.ones(6, dtype=complex),
        None,
        {"x": 1},
        1.0,
    ],
)
def test_bad_wrench(wrench):
    with pytest.raises(FLRSInputError) as info:
        solve(G3, wrench)
    assert info.value.argument == "wrench"


@pytest.mark.parametrize("method", ["flrs", "auto"])
def test_bad_wrench_auto_also_checked(method):
    with pytest.raises(FLRSInputError) as info:
        solve(G3, [np.nan] * 6, method=method)
    assert info.value.argument == "wrench"


def test_nan_in_fast_path_is_caught_by_kernel():
    w = np.array([0.0, 0, 0, 0, 0, np.nan])
    with pytest.raises(FLRSInputError, match="index"):
        solve(G3, w)


def test_wrench_forms_accepted():
    ref = solve(G3, Q).forces
    for w in (
        Q.tolist(),
        tuple(Q),
        Q.astype(np.float32),
        np.array([2, 1, 0, 0, 0, 0]) / 2.0,
        np.stack([Q, Q], axis=1)[:, 0],
    ):  # non-contiguous view
        np.testing.assert_allclose(solve(G3, w).forces, ref, rtol=1e-6)
    np.testing.assert_array_equal(
        solve(G3, [1, 0, 0, 0, 0, 0]).forces, solve(G3, np.array([1.0, 0, 0, 0, 0, 0])).forces
    )


BAD_OPTIONS = [
    ("convergence_offset", -0.1),
    ("convergence_offset", np.nan),
    ("convergence_offset", np.inf),
    ("convergence_offset", "0.05"),
    ("convergence_offset", True),
    ("convergence_offset", [0.05]),
    ("stability_offset", -1.0),
    ("stability_offset", np.nan),
    ("stability_offset", "x"),
    ("stability_offset", False),
    ("max_iterations", -1),
    ("max_iterations", 2.5),
    ("max_iterations", "30"),
    ("max_iterations", True),
    ("max_iterations", np.nan),
    ("max_iterations", 10**9),
    ("extrapolate", 1),
    ("extrapolate", "yes"),
    ("extrapolate", None),
    ("extrapolate", np.nan),
    ("weighting", "Fuzzy"),
    ("weighting", 1),
    ("weighting", None),
    ("weighting", True),
    ("analytic_exponent", 2),
    ("analytic_exponent", 0),
    ("analytic_exponent", -3),
    ("analytic_exponent", 3.0),
    ("analytic_exponent", True),
    ("analytic_exponent", "3"),
    ("rule_base", np.ones((7, 6))),
    ("rule_base", np.zeros((7, 7))),
    ("rule_base", np.full((7, 7), 8)),
    ("rule_base", np.full((7, 7), 2.5)),
    ("rule_base", np.full((7, 7), np.nan)),
    ("rule_base", "RB_ef"),
    ("rule_base", np.ones((7, 7), dtype=bool)),
    ("input_centers", np.arange(6.0)),
    ("input_centers", np.zeros(7)),
    ("input_centers", [1, 0, 2, 3, 4, 5, 6]),
    ("input_centers", [np.nan] * 7),
    ("input_centers", "c_dot"),
    ("output_singletons", np.zeros(6)),
    ("output_singletons", [np.inf] * 7),
    ("output_singletons", [True] * 7),
    ("output_areas", np.zeros(7)),
    ("output_areas", -np.ones(7)),
    ("output_areas", np.ones(8)),
    ("apply_c_max", 0),
    ("apply_c_max", "False"),
    ("history", 1),
    ("history", None),
]


@pytest.mark.parametrize("name,value", BAD_OPTIONS, ids=[f"{n}={v!r}"[:40] for n, v in BAD_OPTIONS])
def test_bad_option(name, value):
    with pytest.raises(FLRSInputError) as info:
        solve(G3, Q, **{name: value})
    assert info.value.argument == name
    with pytest.raises(FLRSInputError) as info:
        solve_batch(G3, PLANAR[:3], **{name: value})
    assert info.value.argument == name


def test_bad_option_not_cached_as_good():
    # a good option cached first must not let an equal-but-wrong-type value through
    solve(G3, Q, extrapolate=True, max_iterations=30)
    with pytest.raises(FLRSInputError):
        solve(G3, Q, extrapolate=1)
    with pytest.raises(FLRSInputError):
        solve(G3, Q, max_iterations=30.0)


def test_unknown_option_lists_valid_ones():
    with pytest.raises(FLRSInputError) as info:
        solve(G3, Q, convergence_ofset=0.1)
    assert info.value.argument == "convergence_ofset"
    assert "convergence_offset" in str(info.value) and "max_iterations" in str(info.value)
    with pytest.raises(FLRSInputError) as info:
        solve(G3, Q, method="auto", tolerance=1)
    assert info.value.argument == "tolerance"


@pytest.mark.parametrize("method", ["FLRS", "nakamura", "", None, 1, ("flrs",)])
def test_unknown_method(method):
    with pytest.raises(FLRSInputError) as info:
        solve(G3, Q, method=method)
    assert info.value.argument == "method"
    assert "clarabel" in str(info.value)
    with pytest.raises(FLRSInputError) as info:
        solve_batch(G3, PLANAR[:2], method=method)
    assert info.value.argument == "method"


def test_bad_grasp():
    for g in (None, "grasp", np.eye(3)):
        with pytest.raises(FLRSInputError) as info:
            solve(g, Q)
        assert info.value.argument == "grasp"
        with pytest.raises(FLRSInputError) as info:
            solve_batch(g, PLANAR[:2])
        assert info.value.argument == "grasp"


@pytest.mark.parametrize(
    "wrenches",
    [
        np.zeros(6),
        np.zeros((3, 5)),
        np.zeros((2, 6, 1)),
        [[np.nan] * 6],
        [["a"] * 6],
        np.ones((2, 6), dtype=bool),
        "w",
    ],
)
def test_bad_wrenches(wrenches):
    with pytest.raises(FLRSInputError) as info:
        solve_batch(G3, wrenches)
    assert info.value.argument == "wrenches"


def test_batch_refuses_history():
    with pytest.raises(FLRSInputError) as info:
        solve_batch(G3, PLANAR[:2], history=True)
    assert info.value.argument == "history"


def test_bad_fallback_options():
    with pytest.raises(FLRSInputError) as info:
        solve(G3, Q, method="auto", fallback_options=3)
    assert info.value.argument == "fallback_options"


def test_analytic_exponent_odd_accepted():
    for n in (1, 3, 5, np.int64(7)):
        assert solve(G3, Q, weighting="analytic", analytic_exponent=n).converged


# --------------------------------------------------------------------------------------
# the result and certification
# --------------------------------------------------------------------------------------
def test_result_is_frozen_and_readonly():
    r = solve(G3, Q)
    assert isinstance(r, SolveResult)
    assert r.method == "flrs" and r.requested_method == "flrs" and r.fallbacks == 0
    with pytest.raises(ValueError):
        r.forces[0, 0] = 1.0
    with pytest.raises(ValueError):
        r.friction_margin[0] = 1.0
    with pytest.raises(AttributeError):
        r.forces = None
    assert r.c_max is not None and r.c_max > 0
    assert r.history is None


def test_history_shapes():
    r = solve(G3, Q, history=True)
    h = r.history
    k = r.iterations
    assert h["forces"].shape == (k + 1, 3, 3) and h["errors"].shape == (k + 1, 3, 3)
    assert (
        h["controlling"].shape == (k,)
        and h["steps"].shape == (k,)
        and h["weights"].shape == (k, 3, 3)
    )
    np.testing.assert_array_equal(h["forces"][-1], r.forces)
    assert not h["errors"][-1].any()  # converged: no contact has an error
    np.testing.assert_array_equal(r.forces, solve(G3, Q).forces)  # history changes nothing


def _kernel_info(grasp, Q, **opts):
    prep = api._prepared(grasp)
    p = api._params(opts)
    _, _, info = K.flrs_solve(
        np.asarray(Q, float), prep.geo, prep.rng, p.fpar, p.ipar, *prep.dummies
    )
    return info


def _cases():
    rng = np.random.default_rng(11)
    out = []
    for m in (3, 4, 5):
        g = SEED_GRASPS[m]
        for q in PLANAR[::7]:
            for opts in (
                {},
                {"max_iterations": 1},
                {"max_iterations": 3},
                {"stability_offset": 0.2, "max_iterations": 2},
            ):
                out.append((g, q, opts))
        for _ in range(5):
            out.append((g, rng.uniform(-1, 1, 6), {"max_iterations": int(rng.integers(0, 6))}))
    out.append((two_contact(), np.array([0, 0, 0, 1.0, 0, 0]), {}))  # outside the range
    out.append((two_contact(bidirectional=[True, False]), np.array([1.0, 1, 0, 0, 0, 0]), {}))
    out.append(
        (SEED_GRASPS[5].with_engagement([1, 0, 1, 0.5, 0]), np.array([-0.7, -0.7, 0, 0, 0, 0]), {})
    )
    return out


def test_kernel_certification_equals_certify():
    n_conv = n_not = 0
    for g, q, opts in _cases():
        r = solve(g, q, **opts)
        ok, residual, margins, _ = certify(g, q, r.forces)
        info = _kernel_info(g, q, **opts)
        assert bool(info[4]) == ok
        assert r.residual == pytest.approx(residual, rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(r.friction_margin, margins, rtol=1e-12, atol=1e-14)
        if r.converged:
            assert ok
            n_conv += 1
        else:
            n_not += 1
    assert n_conv > 10 and n_not > 10


def test_not_converged_never_claims_validity():
    for g, q, opts in _cases():
        r = solve(g, q, **opts)
        if r.status is not Status.CONVERGED:
            assert not r.converged and not r.success
            assert r.message and "converged after" not in r.message


@settings(max_examples=100, deadline=None, derandomize=True, database=None)
@given(
    st.lists(st.floats(-10, 10), min_size=6, max_size=6),
    st.sampled_from([3, 4, 5]),
    st.integers(0, 30),
)
def test_converged_results_pass_certify(w, m, max_iterations):
    g = SEED_GRASPS[m]
    q = np.array(w)
    r = solve(g, q, max_iterations=max_iterations)
    if r.converged:
        assert certify(g, q, r.forces)[0]
    # W F = Q is kept by every iterate, converged or not
    assert wrench_residual(g, r.forces, q) <= 1e-9 * max(1.0, np.linalg.norm(q), r.force_norm)


# --------------------------------------------------------------------------------------
# batch == k x solve
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "opts",
    [
        {},
        {"extrapolate": False},
        {"weighting": "analytic"},
        {"max_iterations": 3},
        {"stability_offset": 0.1, "apply_c_max": True},
    ],
)
def test_batch_equals_k_solves(opts):
    rng = np.random.default_rng(5)
    for g in (SEED_GRASPS[3], SEED_GRASPS[4], SEED_GRASPS[5], two_contact()):
        W = np.vstack(
            [PLANAR, rng.uniform(-1, 1, (20, 6)), np.zeros((1, 6)), [[0, 0, 0, 1.0, 0, 0]]]
        )
        b = solve_batch(g, W, **opts)
        assert len(b) == W.shape[0] and b.requested_method == "flrs"
        for i, q in enumerate(W):
            r = solve(g, q, **opts)
            np.testing.assert_array_equal(b.forces[i], r.forces)
            assert b.status[i] == r.status.value
            assert b.converged[i] == r.converged
            assert b.iterations[i] == r.iterations
            assert b.residual[i] == r.residual
            np.testing.assert_array_equal(b.friction_margin[i], r.friction_margin)
            assert b.method[i] == r.method
            assert b.messages[i] == r.message
            assert (np.isnan(b.c_max[i]) and r.c_max is None) or b.c_max[i] == r.c_max
            assert b.fallbacks[i] == r.fallbacks == 0


def test_batch_readonly_and_empty():
    b = solve_batch(G3, PLANAR[:4])
    with pytest.raises(ValueError):
        b.forces[0, 0, 0] = 1.0
    with pytest.raises(AttributeError):
        b.forces = None
    e = solve_batch(G3, np.zeros((0, 6)))
    assert len(e) == 0 and e.forces.shape == (0, 3, 3)
    assert solve_batch(G3, PLANAR.tolist()).converged.all()


# --------------------------------------------------------------------------------------
# methods dispatched to flrs_core.exact (a stand-in module here)
# --------------------------------------------------------------------------------------
@pytest.fixture
def fake_exact(monkeypatch):
    calls = []

    def _result(grasp, wrench, method, options):
        calls.append((method, dict(options)))
        F = (grasp.pinv @ wrench).reshape(grasp.m, 3)
        return SolveResult(
            F, Status.CONVERGED, "exact answer", method, 7, 0.0, friction_margin(grasp, F)
        )

    mod = types.ModuleType("flrs_core.exact")
    mod.solve_optimal = lambda g, w, **o: _result(g, w, "optimal", o)
    mod.solve_clarabel = lambda g, w, **o: _result(g, w, "clarabel", o)
    mod.solve_optimal_batch = lambda g, ws, **o: [_result(g, w, "optimal", o) for w in ws]
    monkeypatch.setitem(sys.modules, "flrs_core.exact", mod)
    return calls


def test_optimal_and_clarabel_dispatch(fake_exact):
    r = solve(G3, Q, method="optimal", cone_shift=0.1)
    assert r.method == "optimal" and r.requested_method == "optimal"
    assert fake_exact[-1] == ("optimal", {"cone_shift": 0.1})
    r = solve(G3, Q, method="clarabel", warm_start=True)
    assert r.method == "clarabel" and fake_exact[-1] == ("clarabel", {"warm_start": True})
    b = solve_batch(G3, PLANAR[:3], method="optimal")
    assert list(b.method) == ["optimal"] * 3 and b.requested_method == "optimal"
    b = solve_batch(G3, PLANAR[:3], method="clarabel")
    assert list(b.method) == ["clarabel"] * 3


def test_auto_uses_flrs_when_it_converges(fake_exact):
    r = solve(G3, Q, method="auto")
    assert r.converged and r.method == "flrs" and r.requested_method == "auto" and r.fallbacks == 0
    assert not fake_exact


def test_auto_falls_back_when_flrs_fails(fake_exact):
    r = solve(G3, Q, method="auto", max_iterations=0, fallback_options={"cone_shift": 0.2})
    assert r.method == "optimal" and r.requested_method == "auto" and r.fallbacks == 1
    assert "FLRS" in r.message and "iteration limit" in r.message and "exact answer" in r.message
    # one dry run on the zero wrench validates the fallback options up front, then the fallback
    assert fake_exact == [("optimal", {"cone_shift": 0.2})] * 2
    solve(G3, Q, method="auto", max_iterations=0, fallback_options={"cone_shift": 0.2})
    assert len(fake_exact) == 3  # the validated option set is remembered
    b = solve_batch(G3, PLANAR[:6], method="auto", max_iterations=1)
    flrs_rows = solve_batch(G3, PLANAR[:6], max_iterations=1)
    for i in range(6):
        if flrs_rows.converged[i]:
            assert b.method[i] == "flrs" and b.fallbacks[i] == 0
            np.testing.assert_array_equal(b.forces[i], flrs_rows.forces[i])
        else:
            assert b.method[i] == "optimal" and b.fallbacks[i] == 1
            r = solve(G3, PLANAR[i], method="auto", max_iterations=1)
            np.testing.assert_array_equal(b.forces[i], r.forces)
            assert b.messages[i] == r.message
    assert b.fallbacks.sum() > 0 and b.requested_method == "auto"


def test_auto_fallback_warm_started_from_results_is_validated_once(fake_exact):
    """A control loop passes last tick's result as the fallback's warm start: a new
    object every tick, which must not cost a dry-run validation every tick."""
    F = (G3.pinv @ Q).reshape(G3.m, 3)
    results = [
        SolveResult(
            F,
            Status.CONVERGED,
            "x",
            "optimal",
            1,
            0.0,
            friction_margin(G3, F),
            dual=np.full(6, 0.1 * k),
        )
        for k in range(1, 4)
    ]
    for r in results:
        solve(G3, Q, method="auto", max_iterations=0, fallback_options={"warm_start": r})
    assert len(fake_exact) == 1 + 3  # one dry run, then the three fallbacks
    assert [c[1]["warm_start"] for c in fake_exact[1:]] == results


# --------------------------------------------------------------------------------------
# caching and warm-up
# --------------------------------------------------------------------------------------
def test_grasp_cache_follows_the_grasp_object():
    """The kernel inputs and the Solvers solve() keeps live on the grasp (its ``_cache``)
    and die with it: no module holds a grasp, and nothing the cache holds refers back to
    it (no reference cycle: the grasp is freed without the cycle collector)."""
    g = Grasp(G3.positions, G3.normals, 0.4)
    r1 = solve(g, Q)
    prep = api._prepared(g)
    assert api._prepared(g) is prep and g._cache["flrs_inputs"] is prep
    g2 = Grasp(G3.positions, G3.normals, 0.8)  # different friction: different answer
    r2 = solve(g2, Q * 3)
    assert not np.allclose(solve(g, Q * 3).forces, r2.forces)
    np.testing.assert_array_equal(solve(g, Q).forces, r1.forces)
    solve(g, Q, method="auto", max_iterations=0)  # the exact tables and a fallback too
    alive = weakref.ref(g)
    gc.disable()
    try:
        del g, r1, prep
        assert alive() is None
    finally:
        gc.enable()


def test_warmup_returns_time():
    t = flrs_core.warmup()
    assert isinstance(t, float) and t >= 0.0


def test_methods_constant():
    assert flrs_core.METHODS == ("flrs", "optimal", "clarabel", "auto")


def _real_exact():
    """flrs_core.exact itself: an import error fails the test, it never skips it."""
    import flrs_core.exact

    return flrs_core.exact


def test_real_exact_dispatch_and_auto():
    exact = _real_exact()
    g = two_contact()
    q = np.array([1.0, 1.0, 0, 0, 0, 0])
    r = solve(g, q, method="optimal")
    assert r.converged and r.method == "optimal" and r.requested_method == "optimal"
    np.testing.assert_allclose(r.forces.ravel(), [-1.25, 0.5, 0, 2.25, 0.5, 0], atol=1e-6)
    a = solve(g, q, method="auto", max_iterations=1)
    assert (
        a.converged and a.method == "optimal" and a.fallbacks == 1 and a.requested_method == "auto"
    )
    b = solve_batch(SEED_GRASPS[3], PLANAR[:5], method="optimal")
    assert b.converged.all() and list(b.method) == ["optimal"] * 5
    for i in range(5):
        np.testing.assert_allclose(
            b.forces[i], exact.solve_optimal(SEED_GRASPS[3], PLANAR[i]).forces, atol=1e-12
        )
    c = solve(g, q, method="clarabel")
    assert c.converged and c.method == "clarabel"


def test_bad_fallback_values_are_refused_before_flrs_fails():
    """Values of fallback_options were checked only when the fallback ran: {"tol": "abc"}
    passed while FLRS converged and raised the first time it did not."""
    _real_exact()
    assert solve(G3, Q).converged
    for name, bad in (
        ("tol", "abc"),
        ("max_iterations", -1),
        ("cone_shift", -0.1),
        ("weights", np.ones(2)),
        ("warm_start", np.full(6, np.nan)),
    ):
        with pytest.raises(FLRSInputError) as info:
            solve(G3, Q, method="auto", fallback_options={name: bad})
        assert info.value.argument == name
        with pytest.raises(FLRSInputError):
            solve_batch(G3, Q[None], method="auto", fallback_options={name: bad})
    # good values pass, and the auto path stays the FLRS answer
    good = {"tol": 1e-10, "cone_shift": 0.01, "warm_start": np.zeros(6)}
    r = solve(G3, Q, method="auto", fallback_options=good)
    assert r.converged and r.method == "flrs"
    np.testing.assert_array_equal(r.forces, solve(G3, Q).forces)


# --------------------------------------------------------------------------------------
# certification at the overflow edge
# --------------------------------------------------------------------------------------
def test_certify_refuses_forces_whose_norm_overflows():
    """||F|| = inf made scale = inf and every test pass: wrong forces were certified."""
    g = Grasp([[1, 0, 0], [-1, 0, 0], [0, 1, 0]], [[-1, 0, 0], [1, 0, 0], [0, -1, 0]], 0.4)
    wrong = np.array([[0, 1.5e308, 0], [0, -1.5e308, 0], [1e308, 0, 0]])
    ok, residual, margins, reason = certify(g, np.zeros(6), wrong)
    assert not ok and "overflow" in reason
    assert not certify(g, np.array([1.0, 0, 0, 0, 0, 0]), [[1e308] * 3, [0] * 3, [0] * 3])[0]
    # just below the edge: a pure squeeze of 1e307 N is valid and certified
    squeeze = np.array([[-1e307, 0, 0], [1e307, 0, 0], [0, 0, 0]])
    assert certify(g, np.zeros(6), squeeze)[0]
    assert not certify(g, np.zeros(6), squeeze * 17.0)[0]  # 1.7e308 each: ||F|| overflows


def _kernel_certify(g, Q, F):
    """The FLRS kernel's certification of forces F for the wrench Q (object frame): the
    kernel works in the grasp's frame, so Q goes there first, as the kernel takes it."""
    prep = api._prepared(g)
    F = np.ascontiguousarray(F, dtype=np.float64)
    Qn, qbound = flrs_core.frame.to_frame_with_bound(g.frame, np.asarray(Q, dtype=np.float64))
    margin = np.empty(g.m)
    residual = K._residual(Qn, prep.geo, F)
    return K._certify(Qn, prep.geo, F, float(np.linalg.norm(Qn)), residual, margin, qbound), margin


def test_kernel_certification_refuses_overflow_and_nan():
    g = Grasp([[1, 0, 0], [-1, 0, 0], [0, 1, 0]], [[-1, 0, 0], [1, 0, 0], [0, -1, 0]], 0.4)
    wrong = np.array([[0, 1.5e308, 0], [0, -1.5e308, 0], [1e308, 0, 0]])
    assert not _kernel_certify(g, np.zeros(6), wrong)[0]
    squeeze = np.array([[-1e307, 0, 0], [1e307, 0, 0], [0, 0, 0]])
    assert _kernel_certify(g, np.zeros(6), squeeze)[0]
    assert not _kernel_certify(g, np.zeros(6), squeeze * 17.0)[0]
    nan = squeeze / 1e307
    nan[2, 1] = np.nan
    valid, margin = _kernel_certify(g, np.zeros(6), nan)
    assert not valid and np.isnan(margin[2])


def test_certification_is_measured_in_the_grasps_frame():
    """Contacts 1e20 m from the origin (seed grasp 3 scaled by 1e20): measured in the
    object frame, moments of 1e20 N m cancel and a residual computed as 1e-13 hid a
    true one of 347 N m, so nothing could be certified.  In the grasp's frame (moments
    about the centroid, lengths in units of the grasp's size, issue #12) it is the seed
    grasp again: the same answer, certified, with a negligible rounding bound; and
    forces that are wrong by 1e-6 of a moment arm are still refused."""
    g0 = SEED_GRASPS[3]
    g = Grasp(g0.positions * 1e20, g0.normals)
    q = PLANAR[5]
    r, r0 = solve(g, q), solve(g0, q)
    assert r.converged and r0.converged and r.iterations == r0.iterations
    np.testing.assert_allclose(r.forces, r0.forces, rtol=1e-12, atol=1e-12)
    F = np.asarray(r.forces)
    assert certify(g, q, F)[0] and _kernel_certify(g, q, F)[0]
    for grasp in (g, g0):
        assert flrs_core.result.residual_rounding_bound(grasp, F, q) < 1e-13 * np.linalg.norm(F)
    # a force couple the size of 1e-6 of the grasp's moment arm: refused in both frames
    bad = F.copy()
    bad[0, 2] += 1e-6
    bad[2, 2] -= 1e-6
    for grasp in (g, g0):
        assert not certify(grasp, q, bad)[0] and not _kernel_certify(grasp, q, bad)[0]


def test_packed_integer_options_have_no_undefined_slot():
    """ipar was np.empty: a slot _pack did not set (the range-test switch) held whatever
    the memory held, and FLRS skipped its range test depending on earlier tests."""
    junk = np.full(4 * K.IP_SIZE, 7, dtype=np.int64)  # leave non-zero memory behind
    del junk
    p = api._pack(api.FLRS_OPTIONS)
    assert p.ipar[K.IP_NO_RANGE] == 0
    g = Grasp([[1.0, 0, 0], [-1.0, 0, 0]], [[-1.0, 0, 0], [1.0, 0, 0]], 0.4)
    r = solve(g, [0, 0, 0, 1.0, 0, 0], max_iterations=7)  # a fresh option set
    assert r.status is Status.INFEASIBLE and r.iterations == 0

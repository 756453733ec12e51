"""Reliability of flrs_core: every answer is valid or says it is not.

* Property-based (hypothesis, derandomized, no database): random grasps and wrenches
  from 1e-3 to 1e4 N through every method; validity recomputed with numpy
  (``_reliability_helpers``), feasibility decided by an LP on friction pyramids.
* Scale: the convergence offset dX is an absolute force by default (documented in
  :mod:`flrs_core.api`); ``relative_offset=True`` makes FLRS scale invariant.
* Degenerate geometry: two contacts (rank 5), collinear, coplanar, nearly coincident,
  tiny engagement.  pytest.ini turns every warning into an error.
* Bounded iterations.

The fuzzing of malformed input is in ``test_fuzz.py``.
"""

from __future__ import annotations

import math

import _reliability_helpers as H
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import flrs_core
import flrs_core.frame
from flrs_core import METHODS, FLRSInputError, Grasp, Status, solve, solve_batch
from flrs_core import _flrs_kernel as K
from flrs_core import _validation as V

PROFILE = dict(
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
NOT_VALID = (Status.NOT_CONVERGED, Status.INFEASIBLE, Status.FAILED)


def instance(seed, m, kind, exponent, engagement=False, bidirectional=False):
    g = H.make_grasp(Grasp, seed, m, kind, engagement=engagement, bidirectional=bidirectional)
    return g, H.make_wrench(seed, 10.0**exponent)


def check_result(g, Q, r, method):
    """The project's promise, checked independently of flrs_core."""
    assert isinstance(r.status, Status)
    assert isinstance(r.message, str) and r.message.strip(), r
    assert r.forces.shape == (g.m, 3)
    if r.status is Status.CONVERGED:
        reported = np.array(r.friction_margin, dtype=float)
        problems = H.validity_problems(g, Q, r.forces, reported)
        assert not problems, (method, r, problems)
    else:
        assert r.status in NOT_VALID
    if r.status is Status.INFEASIBLE and r.certificate is not None:
        assert not H.certificate_problems(g, Q, r.certificate), (method, r)
    if r.status is Status.INFEASIBLE and r.method == "flrs":
        # FLRS claims infeasibility only for a wrench outside range(W_e): W_i^T d = 0
        assert r.certificate is not None, r
        assert not H.range_certificate_problems(g, Q, r.certificate), (method, r)
        assert not H.in_engaged_range(g, Q), (method, r)
    if r.method == "flrs":
        assert 0 <= r.iterations <= flrs_core.api.FLRS_OPTIONS["max_iterations"]


grasps = st.tuples(
    st.integers(0, 2**31 - 1),  # seed
    st.integers(2, 6),  # contacts
    st.sampled_from(H.KINDS),
    st.sampled_from([-3, -2, -1, 0, 0, 1, 2, 3, 4]),  # wrench scale 1e-3 .. 1e4
    st.booleans(),  # random engagement
    st.booleans(),  # some bi-directional contacts
)


# --------------------------------------------------------------------------------------
# every result is valid, or says it is not; auto is valid on every feasible instance
# --------------------------------------------------------------------------------------
@settings(max_examples=300, **PROFILE)
@given(grasps)
def test_every_result_is_valid_or_says_it_is_not(case):
    seed, m, kind, exponent, eng, bidir = case
    g, Q = instance(seed, m, kind, exponent, eng, bidir)
    feas = H.feasibility(g, Q)
    for method in METHODS:
        r = solve(g, Q, method=method)
        check_result(g, Q, r, method)
        if feas == "feasible":
            # no solver may call a robustly feasible instance infeasible
            assert r.status is not Status.INFEASIBLE, (method, r)
            if method in ("optimal", "auto"):  # clarabel: see test_clarabel_large_wrench
                assert r.status is Status.CONVERGED, (method, r)
        elif feas == "infeasible":
            assert r.status is not Status.CONVERGED, (method, r)
            if method in ("optimal", "auto"):
                assert r.status is Status.INFEASIBLE, (method, r)


@settings(max_examples=150, **PROFILE)
@given(
    grasps,
    st.sampled_from([0.0, 0.05, 0.3]),
    st.sampled_from([0.0, 0.02]),
    st.booleans(),
    st.sampled_from(["fuzzy", "analytic"]),
)
def test_flrs_options_never_give_an_invalid_converged(case, dX, fc, extrapolate, weighting):
    seed, m, kind, exponent, eng, bidir = case
    g, Q = instance(seed, m, kind, exponent, eng, bidir)
    options = dict(
        convergence_offset=dX, stability_offset=fc, extrapolate=extrapolate, weighting=weighting
    )
    for rel in (False, True):
        for method in ("flrs", "auto"):
            r = solve(g, Q, method=method, relative_offset=rel, **options)
            check_result(g, Q, r, method)


def test_auto_is_valid_on_every_feasible_instance_of_a_fixed_study():
    """A deterministic sweep (not hypothesis) so that the count of feasible instances is
    known: auto must answer every robustly feasible one with valid forces."""
    feasible = infeasible = 0
    for seed in range(150):
        m = 2 + seed % 5
        g, Q = instance(seed, m, H.KINDS[seed % len(H.KINDS)], (seed % 8) - 3)
        feas = H.feasibility(g, Q)
        r = solve(g, Q, method="auto")
        check_result(g, Q, r, "auto")
        if feas == "feasible":
            feasible += 1
            assert r.status is Status.CONVERGED, (seed, r)
        elif feas == "infeasible":
            infeasible += 1
            assert r.status is Status.INFEASIBLE, (seed, r)
    print(f"\nauto study: {feasible} robustly feasible, {infeasible} robustly infeasible of 150")
    assert feasible >= 60 and infeasible >= 10


# --------------------------------------------------------------------------------------
# solve and solve_batch agree, every method
# --------------------------------------------------------------------------------------
@settings(max_examples=60, **PROFILE)
@given(grasps, st.integers(1, 5))
def test_solve_and_solve_batch_agree(case, k):
    seed, m, kind, exponent, eng, bidir = case
    g = H.make_grasp(Grasp, seed, m, kind, engagement=eng, bidirectional=bidir)
    Qs = np.array([H.make_wrench(seed + b, 10.0**exponent) for b in range(k)])
    Qs[0] = 0.0 if k > 2 else Qs[0]
    for method in METHODS:
        batch = solve_batch(g, Qs, method=method)
        assert len(batch) == k and batch.requested_method == method
        assert batch.forces.shape == (k, m, 3) and batch.friction_margin.shape == (k, m)
        for b in range(k):
            r = solve(g, Qs[b], method=method)
            assert batch.status[b] == r.status.value, (method, b, batch.messages[b], r)
            assert batch.converged[b] == r.converged
            assert batch.method[b] == r.method
            assert batch.fallbacks[b] == r.fallbacks
            if method in ("flrs", "auto") and r.method == "flrs":
                np.testing.assert_array_equal(batch.forces[b], r.forces)
                assert batch.iterations[b] == r.iterations
                assert batch.messages[b] == r.message
            elif r.status is Status.CONVERGED:
                # clarabel's absolute 1e-10 tolerances (test_clarabel_is_scale_invariant):
                # two solves of a 1e-2 N wrench agree to ~1e-5 relative only
                tol = 1e-4 if r.method == "clarabel" else 1e-7
                np.testing.assert_allclose(
                    batch.forces[b],
                    r.forces,
                    rtol=0,
                    atol=tol * max(r.force_norm, 1e-300),
                    err_msg=method,
                )
            if batch.converged[b]:
                assert not H.validity_problems(g, Qs[b], batch.forces[b], batch.friction_margin[b])


@pytest.mark.parametrize("method", METHODS)
def test_empty_batch_is_an_empty_result(method):
    b = solve_batch(flrs_core.SEED_GRASPS[3], np.zeros((0, 6)), method=method)
    assert len(b) == 0 and b.forces.shape == (0, 3, 3) and b.friction_margin.shape == (0, 3)


# --------------------------------------------------------------------------------------
# scale: 1e-3 N .. 1e4 N
# --------------------------------------------------------------------------------------
SCALES = [1e-3, 2.0**-7, 0.01, 0.37, 1.0, 3.0, 2.0**5, 100.0, 1e3, 1e4]


def _scale_cases():
    out = []
    for seed in range(12):
        g, Q = instance(1000 + seed, 3 + seed % 3, H.KINDS[seed % 3], 0)
        out.append((g, Q))
    return out


def test_relative_offset_makes_flrs_scale_invariant():
    n_iterating = 0
    for g, Q in _scale_cases():
        ref = solve(g, Q, relative_offset=True)
        n_iterating += ref.iterations > 0
        for c in SCALES:
            r = solve(g, c * Q, relative_offset=True)
            assert r.status is ref.status, (c, r, ref)
            assert r.iterations == ref.iterations
            exact = math.frexp(c)[0] == 0.5  # a power of two: every operation scales exactly
            np.testing.assert_allclose(
                r.forces,
                c * ref.forces,
                rtol=0 if exact else 1e-8,
                atol=0 if exact else 1e-10 * c * max(1.0, ref.force_norm),
            )
            check_result(g, c * Q, r, "flrs")
    assert n_iterating >= 6  # the comparison is not only of pseudoinverse starts


def test_absolute_offset_is_a_force_small_wrenches_need_a_smaller_one():
    """Documented behaviour of the default: dX = 0.05 N whatever ||Q||.  Scaling the
    offset with the wrench by hand gives the scale-invariant answer; keeping 0.05 N on
    a 1 mN wrench squeezes the contacts with forces of order dX."""
    squeezed = 0
    for g, Q in _scale_cases():
        ref = solve(g, Q)  # unit wrench, dX = 0.05
        for c in (1e-3, 0.01, 100.0, 1e4):
            # relative_offset scales dX with the wrench's norm in the grasp's frame
            qn = flrs_core.frame.wrench_norm(g.frame, c * Q)
            by_hand = solve(g, c * Q, convergence_offset=0.05 * qn)
            rel = solve(g, c * Q, relative_offset=True)
            np.testing.assert_allclose(by_hand.forces, rel.forces, rtol=1e-9, atol=1e-12 * c)
            absolute = solve(g, c * Q)
            check_result(g, c * Q, absolute, "flrs")
        small = solve(g, 1e-3 * Q)
        if ref.iterations > 0 and small.converged:
            # forces far above the 1e-3 scaled answer: dX dominates
            squeezed += small.force_norm > 5.0 * 1e-3 * ref.force_norm
    assert squeezed >= 3


@pytest.mark.parametrize("c", SCALES)
def test_optimal_is_scale_invariant(c):
    _exact_scale_invariance(c, "optimal")


def test_clarabel_is_scale_invariant():
    """Was broken (absolute 1e-10 tolerances on the unscaled problem: 3e-4 relative error at
    ||Q|| ~ 1e-3, an infeasible 1e4 wrench reported FAILED); fixed in exact.py meanwhile."""
    for c in SCALES:
        _exact_scale_invariance(c, "clarabel")


def _exact_scale_invariance(c, method):
    for g, Q in _scale_cases()[:6]:
        if True:
            ref = solve(g, Q, method=method)
            r = solve(g, c * Q, method=method)
            assert r.status is ref.status, (method, c, r, ref)
            if ref.converged:
                np.testing.assert_allclose(
                    r.forces, c * ref.forces, rtol=1e-5, atol=1e-7 * c * ref.force_norm
                )
            check_result(g, c * Q, r, method)


@pytest.mark.parametrize("c", [1e-300, 1e-200, 1e-160, 1e-100, 1e30, 1e49])
def test_extreme_wrench_magnitudes_are_valid_or_honest(c):
    """FLRS used to claim CONVERGED for 1e-200 N wrenches whose forces were outside the
    cones: the squared tangential force underflowed to 0 in the kernel and in certify."""
    for g, Q in _scale_cases()[:4]:
        for method in METHODS:
            for rel in (False, True) if method in ("flrs", "auto") else (None,):
                opts = {} if rel is None else {"relative_offset": rel}
                r = solve(g, c * Q, method=method, **opts)
                check_result(g, c * Q, r, method)


def test_wrench_above_the_magnitude_limit_is_refused_by_every_method():
    g = flrs_core.SEED_GRASPS[4]
    assert K.WRENCH_LIMIT == V.MAGNITUDE_LIMIT
    for method in METHODS:
        for Q in (
            np.array([1e51, 0, 0, 0, 0, 0]),
            [0, 0, 0, 0, 0, -2e50],
            np.array([1e50, 0, 0, 0, 0, -1.0000001e50]),
        ):
            with pytest.raises(FLRSInputError, match="wrench") as info:
                solve(g, Q, method=method)
            assert info.value.argument == "wrench"
            with pytest.raises(FLRSInputError) as info:
                solve_batch(g, np.array([Q, Q], dtype=float), method=method)
            assert info.value.argument == "wrenches"
        assert solve(g, np.array([1e50, 0, 0, 0, 0, 0]), method=method).status in Status
        # every component at the limit: accepted (its norm is above the limit)
        assert solve(g, np.full(6, 1e50) * [1, -1, 1, -1, 1, -1], method=method).status in Status


@pytest.mark.parametrize("method", ["optimal", "auto"])
def test_exact_tiny_wrench(method):
    """Was CONVERGED with forces outside the cones by ~6 ||F|| at ||Q|| ~ 1e-200 (squared
    norms underflowing); passes since the robust norms of result.certify / exact.py."""
    g, Q = _scale_cases()[0]
    for c in (1e-300, 1e-200):
        check_result(
            g,
            c * Q,
            solve(g, c * Q, method=method, max_iterations=0)
            if method == "auto"
            else solve(g, c * Q, method=method),
            method,
        )


def test_optimal_bidirectional_margin():
    """Bi-directional contacts report +inf margin (no cone); the others agree with
    friction_margin() to rounding."""
    P = [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
    g = Grasp(P, -np.array(P), 0.5, bidirectional=[False, True, False, True])
    r = solve(g, [0.1, 0.2, 0.3, 0, 0, 0], method="optimal")
    assert r.converged
    expected = flrs_core.friction_margin(g, r.forces)
    assert np.all(np.isposinf(r.friction_margin[[1, 3]]))
    np.testing.assert_allclose(r.friction_margin, expected, rtol=1e-12, atol=1e-12 * r.force_norm)


def test_clarabel_large_wrench():
    """Was FAILED ('PrimalInfeasible, but its certificate does not verify') on this robustly
    feasible instance (|Q| ~ 1e4, partial engagement); fixed in exact.py meanwhile."""
    g, Q = instance(23, 5, "coplanar", 4, True, False)
    assert H.feasibility(g, Q) == "feasible"
    assert solve(g, Q, method="optimal").converged
    assert solve(g, Q, method="clarabel").converged


# --------------------------------------------------------------------------------------
# degenerate geometry
# --------------------------------------------------------------------------------------
def two_contacts(mu=0.4):
    return Grasp([[1.0, 0, 0], [-1.0, 0, 0]], [[-1.0, 0, 0], [1.0, 0, 0]], mu)


@pytest.mark.parametrize("method", METHODS)
def test_two_contacts_moment_about_their_axis_is_infeasible(method):
    g = two_contacts()
    assert g.rank == 5
    for Q in ([0, 0, 0, 1.0, 0, 0], [0.2, 0.1, 0, -0.5, 0, 0], [0, 0, 1, 1e-3, 0, 0]):
        r = solve(g, Q, method=method)
        assert r.status is Status.INFEASIBLE, r
        assert (
            r.certificate is not None and "infeasible" in r.message or "no admissible" in r.message
        )
        assert not H.certificate_problems(g, Q, r.certificate)
        check_result(g, Q, r, method)


@pytest.mark.parametrize("method", METHODS)
def test_two_contacts_solvable_wrenches(method):
    g = two_contacts()
    for Q in (
        [1.0, 1.0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0.3, 0],
        [0, 0.2, 0.3, 0, 0, -0.1],
        [0, 0, 0, 0, 0, 0],
    ):
        r = solve(g, Q, method=method)
        check_result(g, Q, r, method)
        if method != "flrs":
            assert r.status is Status.CONVERGED, r


@pytest.mark.parametrize("method", METHODS)
def test_collinear_contacts(method):
    g = Grasp(
        [[-1.0, 0, 0], [0.0, 0, 0], [1.0, 0, 0]],
        [[1.0, 0.2, 0], [0, 1.0, 0], [-1.0, 0.1, 0.3]],
        0.5,
    )
    assert g.rank == 5
    for Q in ([0, 0, 0, 1, 0, 0], [0, 0.5, 0, 0, 0, 0.1], [0, 1, 0, 0, 0, 0]):
        r = solve(g, Q, method=method)
        check_result(g, Q, r, method)
        if Q[3] != 0:
            assert r.status is Status.INFEASIBLE, r


@pytest.mark.parametrize("method", METHODS)
def test_coplanar_and_nearly_coincident_contacts(method):
    ring = np.array([[math.cos(a), math.sin(a), 0.0] for a in np.linspace(0, 2 * math.pi, 5)[:-1]])
    coplanar = Grasp(ring, -ring, 0.6)
    # contacts 0 and 1 at 1e-8 of the grasp size: above the coincidence tolerance 1e-9
    close = ring.copy()
    close[1] = close[0] + np.array([0.0, 0.0, 1e-8])
    near = Grasp(close, -ring + np.array([0, 0, 0.1]), 0.6)
    assert coplanar.rank == 6
    with pytest.raises(FLRSInputError, match="coincide"):
        Grasp(np.vstack([ring, ring[:1] + 1e-10]), np.vstack([-ring, -ring[:1]]), 0.6)
    for g in (coplanar, near):
        for seed in range(8):
            Q = H.make_wrench(seed)
            r = solve(g, Q, method=method)
            check_result(g, Q, r, method)
            b = solve_batch(g, Q[None, :], method=method)
            assert b.status[0] == r.status.value


@pytest.mark.parametrize("method", METHODS)
def test_disengaged_grasp(method):
    P = [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]]
    g = Grasp(P, -np.array(P), 0.5, engagement=[0.0, 0.0, 0.0])
    assert solve(g, np.zeros(6), method=method).status is Status.CONVERGED
    r = solve(g, [0.1, 0, 0, 0, 0, 0], method=method)
    assert r.status is Status.INFEASIBLE, r
    assert np.all(r.forces == 0.0)


@pytest.mark.parametrize("s", [1e-6, 1e-12])
@pytest.mark.parametrize("method", METHODS)
def test_small_engagement(method, s):
    P = [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
    g = Grasp(P, -np.array(P), 0.8, engagement=[1.0, s, 1.0, 1.0])
    for seed in range(5):
        Q = H.make_wrench(seed)
        check_result(g, Q, solve(g, Q, method=method), method)


@pytest.mark.parametrize("method", ["optimal", "clarabel", "auto"])
def test_tiny_engagement_exact(method):
    """Engagement 1e-300 made 1/s^2 overflow: ZeroDivisionError in _dual_kernel (optimal,
    auto), divide-by-zero RuntimeWarning (clarabel); fixed in exact.py meanwhile."""
    P = [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
    g = Grasp(P, -np.array(P), 0.4, engagement=[1e-300] * 4)
    Q = np.array([0.3, 0.2, 0.1, 0.1, 0, 0])
    check_result(g, Q, solve(g, Q, method=method), method)


def test_tiny_engagement_flrs_is_honest():
    P = [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
    g = Grasp(P, -np.array(P), 0.4, engagement=[1e-300] * 4)
    Q = np.array([0.3, 0.2, 0.1, 0.1, 0, 0])
    check_result(g, Q, solve(g, Q), "flrs")


@pytest.mark.parametrize("mu", [1e-300, 1e-200, 1e-12, 1e6, 1e50])
@pytest.mark.parametrize("method", METHODS)
def test_extreme_friction(method, mu):
    """mu**2 underflowed to 0 made the FLRS kernel raise ZeroDivisionError (C_max factor)."""
    P = [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
    g = Grasp(P, -np.array(P), mu)
    for Q in ([0.3, 0.2, 0.1, 0.1, 0, 0], [-0.3, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0]):
        r = solve(g, Q, method=method)
        check_result(g, Q, r, method)
        if mu <= 1e-12 and Q[1] > 0:  # frictionless: +y force impossible
            assert r.status is not Status.CONVERGED


# --------------------------------------------------------------------------------------
# bounded iterations
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("max_iterations", [0, 1, 2, 3, 4, 7, 30])
def test_flrs_never_runs_past_its_iteration_cap(max_iterations):
    seen_cap = 0
    for seed in range(40):
        g, Q = instance(seed, 3 + seed % 4, H.KINDS[seed % len(H.KINDS)], 0)
        r = solve(g, Q, max_iterations=max_iterations)
        assert 0 <= r.iterations <= max_iterations
        check_result(g, Q, r, "flrs")
        seen_cap += r.iterations == max_iterations and not r.converged
        h = solve(g, Q, max_iterations=max_iterations, history=True)
        assert h.iterations == r.iterations and h.history["forces"].shape[0] == r.iterations + 1
        b = solve_batch(g, Q[None, :], max_iterations=max_iterations)
        assert b.iterations[0] == r.iterations
        a = solve(g, Q, method="auto", max_iterations=max_iterations)
        check_result(g, Q, a, "auto")
    if max_iterations <= 2:
        assert seen_cap > 0


@pytest.mark.parametrize("max_iterations", [0, 1, 5, 50])
def test_optimal_never_runs_past_its_iteration_cap(max_iterations):
    for seed in range(20):
        g, Q = instance(seed, 3 + seed % 4, H.KINDS[seed % len(H.KINDS)], 0)
        r = solve(g, Q, method="optimal", max_iterations=max_iterations)
        check_result(g, Q, r, "optimal")
        if r.method == "optimal":
            assert r.iterations <= max_iterations

"""Issue #12: the same problem moved, turned or rescaled gets the same answer, moved.

A *hidden* grasp (contacts about a unit size, near the origin) and wrench are made by
``_reliability_helpers``; the problem the solvers see is that grasp rotated by R, scaled
by a length factor ``lam`` and put ``D`` grasp sizes away from the object origin, with
the wrench scaled by ``kappa`` and its moment taken about that origin::

    p' = lam R p + t,   n' = R n,   Q'_f = kappa R Q_f,
    Q'_m = kappa lam R Q_m + t x Q'_f,          |t| = D lam size

The answer must be ``kappa R F`` of the hidden problem: the same status, and for
``optimal`` and ``auto`` every robustly feasible instance (an LP on friction pyramids,
not flrs_core, decides) converged with the optimum's norm to 1e-6.  Every converged
answer of every method is checked with exact rational arithmetic (``_reliability_helpers``)
and every infeasibility certificate without the cancellation of far-away moments.

Ranges (hypothesis, derandomized): origins up to 1e6 grasp sizes away, length scales
1e-6 .. 1e6, wrench scales 1e-9 .. 1e9, 2-7 contacts of every kind of the helpers',
random engagement and bi-directional contacts.
"""

from __future__ import annotations

import _reliability_helpers as H
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flrs_core import Grasp, Status, certify, exact, solve, solve_batch

PROFILE = dict(
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
#: the floor of issue #12: optimal's norm within 1e-6 of the hidden problem's optimum
NORM_RTOL = 1e-6


def rotation(rng):
    """A uniformly random rotation matrix (from a unit quaternion)."""
    q = rng.normal(size=4)
    a, b, c, d = q / np.linalg.norm(q)
    return np.array(
        [
            [a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
            [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
            [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d],
        ]
    )


def moved(g0, Q0, seed, distance, lam, kappa):
    """The hidden problem ``(g0, Q0)`` turned, scaled by ``lam`` and put ``distance``
    grasp sizes from the origin, the wrench scaled by ``kappa``: ``(grasp, wrench, R)``."""
    rng = np.random.default_rng([seed, 99])
    R = rotation(rng)
    u = rng.normal(size=3)
    t = distance * lam * g0.scale * u / np.linalg.norm(u)
    P = lam * (np.asarray(g0.positions) @ R.T) + t
    N = np.asarray(g0.normals) @ R.T
    g = Grasp(P, N, g0.friction, engagement=g0.engagement, bidirectional=g0.bidirectional)
    f = kappa * (R @ Q0[:3])
    Q = np.concatenate([f, kappa * lam * (R @ Q0[3:]) + np.cross(t, f)])
    return g, Q, R


def check_answer(g, Q, r):
    """Every converged answer valid (exact residual), every certificate a certificate."""
    if r.status is Status.CONVERGED:
        problems = H.validity_problems(g, Q, r.forces, r.friction_margin)
        assert not problems, (r, problems)
        assert certify(g, Q, r.forces)[0], r  # one gate: nothing converged that certify refuses
    if r.status is Status.INFEASIBLE:
        assert r.certificate is not None, r
        assert not H.exact_certificate_problems(g, Q, r.certificate), r


def exponent(low, high):
    """A log10 in [low, high]: a whole decade (spread evenly by hypothesis) plus a
    fraction of one."""
    return st.builds(
        lambda e, f: min(e + f, float(high)), st.integers(low, high), st.floats(0.0, 1.0)
    )


problems = st.tuples(
    st.integers(0, 2**31 - 1),  # seed of the hidden grasp and the motion
    st.integers(2, 7),  # contacts
    st.sampled_from(H.KINDS),
    st.booleans(),  # random engagement
    st.booleans(),  # some bi-directional contacts
    st.one_of(st.just(0.0), exponent(0, 6)),  # log10 of the distance in grasp sizes
    exponent(-6, 6),  # log10 of the length scale
    exponent(-9, 9),  # log10 of the wrench scale
)


@settings(max_examples=120, **PROFILE)
@given(problems)
def test_moving_turning_or_rescaling_a_problem_moves_its_answer(case):
    seed, m, kind, eng, bidir, log_d, log_l, log_k = case
    g0 = H.make_grasp(Grasp, seed, m, kind, engagement=eng, bidirectional=bidir)
    Q0 = H.make_wrench(seed)
    distance = 0.0 if log_d == 0.0 else 10.0**log_d
    lam, kappa = 10.0**log_l, 10.0**log_k
    g, Q, R = moved(g0, Q0, seed, distance, lam, kappa)
    hidden = solve(g0, Q0, method="optimal")
    feas = H.feasibility(g0, Q0)  # independent of flrs_core, on the hidden problem
    results = {method: solve(g, Q, method=method) for method in ("optimal", "auto")}
    results["flrs"] = solve(g, Q, relative_offset=True)
    for r in results.values():
        check_answer(g, Q, r)
    opt = results["optimal"]
    if feas == "feasible":
        assert opt.converged and results["auto"].converged, (case, opt, results["auto"])
    elif feas == "infeasible":
        assert opt.status is Status.INFEASIBLE and results["auto"].status is Status.INFEASIBLE
    # the same answer, moved: status, and the optimum (its norm, and the forces)
    assert opt.status is hidden.status, (case, opt, hidden)
    if hidden.converged:
        n0 = hidden.force_norm
        assert abs(opt.force_norm / kappa - n0) <= NORM_RTOL * n0, (
            case,
            opt.force_norm / kappa,
            n0,
        )
        np.testing.assert_allclose(
            np.asarray(opt.forces) / kappa,
            np.asarray(hidden.forces) @ R.T,
            rtol=0,
            atol=NORM_RTOL * max(n0, 1e-300),
        )
    # one feasibility decision: FLRS never calls infeasible what optimal solves
    if opt.converged:
        assert results["flrs"].status is not Status.INFEASIBLE, (case, results["flrs"])


@settings(max_examples=40, **PROFILE)
@given(problems)
def test_flrs_answer_moves_with_the_problem(case):
    """FLRS works in the grasp's frame with an offset relative to the wrench there: its
    iteration on the moved problem is the hidden problem's, to rounding."""
    seed, m, kind, eng, bidir, log_d, log_l, log_k = case
    g0 = H.make_grasp(Grasp, seed, m, kind, engagement=eng, bidirectional=bidir)
    Q0 = H.make_wrench(seed)
    g, Q, R = moved(
        g0, Q0, seed, 0.0 if log_d == 0.0 else 10.0 ** min(log_d, 4.0), 10.0**log_l, 10.0**log_k
    )
    r0 = solve(g0, Q0, relative_offset=True)
    r = solve(g, Q, relative_offset=True)
    check_answer(g, Q, r)
    if r0.converged and r0.iterations <= 10:
        # a short iteration is not chaotic: the same path, the same forces to rounding
        assert r.converged and r.iterations == r0.iterations, (case, r, r0)
        kappa = 10.0**log_k
        np.testing.assert_allclose(
            np.asarray(r.forces) / kappa,
            np.asarray(r0.forces) @ R.T,
            rtol=0,
            atol=1e-6 * r0.force_norm,
        )


# --------------------------------------------------------------------------------------
# the far-origin sets, as fixed studies (counts known)
# --------------------------------------------------------------------------------------
def far_origin_study(count, distances, wrench_scales, seed0):
    """Feasible hidden problems moved to far origins, with their hidden optimum."""
    out = []
    seed = seed0
    while len(out) < count:
        seed += 1
        m = 3 + seed % 8
        g0 = H.make_grasp(Grasp, seed, m, H.KINDS[seed % len(H.KINDS)], engagement=seed % 3 == 0)
        Q0 = H.make_wrench(seed)
        if H.feasibility(g0, Q0) != "feasible":
            continue
        rng = np.random.default_rng([seed, 5])
        d = 10.0 ** rng.uniform(*np.log10(distances))
        lam = 10.0 ** rng.uniform(-4.0, 4.0)
        kappa = 10.0 ** rng.uniform(*np.log10(wrench_scales))
        g, Q, R = moved(g0, Q0, seed, d, lam, kappa)
        out.append((seed, g0, Q0, g, Q, kappa))
    return out


def test_far_origin_small_wrenches_are_answered_optimally():
    """Item 3: 13 of 600 feasible instances with contacts 95-1,500 grasp sizes from the
    origin and small wrenches were not converged by optimal or auto.  Item 6: origins
    10-10,000 grasp sizes away changed the optimum's norm by up to 1e-3."""
    cases = far_origin_study(60, (95.0, 1500.0), (1e-4, 1e-2), 1000) + far_origin_study(
        60, (10.0, 1e4), (1e-3, 1e3), 5000
    )
    for seed, g0, Q0, g, Q, kappa in cases:
        hidden = solve(g0, Q0, method="optimal")
        assert hidden.converged, seed
        for method in ("optimal", "auto"):
            r = solve(g, Q, method=method)
            assert r.converged, (seed, method, r)
            check_answer(g, Q, r)
        r = solve(g, Q, method="optimal")
        assert r.optimal_verified, (seed, r)
        n0 = hidden.force_norm
        assert abs(r.force_norm / kappa - n0) <= NORM_RTOL * n0, (seed, r.force_norm / kappa, n0)


def test_certify_does_not_depend_on_the_origin_or_the_unit():
    """certify() judges the same forces the same way wherever the grasp is: a valid
    answer moved 1e6 grasp sizes away (the rounding bound once refused it) stays valid,
    and forces off by 1e-6 of the wrench stay refused."""
    g0 = H.make_grasp(Grasp, 3, 5, "sphere")
    Q0 = H.make_wrench(3)
    r0 = solve(g0, Q0, method="optimal")
    assert r0.converged
    for d, lam in ((1e6, 1.0), (1e6, 1e-6), (1e3, 1e6), (0.0, 1e-6)):
        g, Q, R = moved(g0, Q0, 3, d, lam, 1.0)
        F = np.asarray(r0.forces) @ R.T
        # the moved forces, re-solved for the moved wrench to rounding (one least-norm
        # correction in exact arithmetic is not needed: certify has 1e-9 of room)
        valid, res, _, why = certify(g, Q, F)
        assert valid, (d, lam, res, why)
        bad = F.copy()
        bad[0] += 1e-6 * np.linalg.norm(Q0) * np.array([0.0, 0.0, 1.0])
        assert not certify(g, Q, bad)[0], (d, lam)


@pytest.mark.parametrize("method", ["optimal", "auto", "flrs"])
def test_batch_of_moved_problems_equals_looped_solves(method):
    g0 = H.make_grasp(Grasp, 8, 6, "box", engagement=True)
    Qs0 = np.array([H.make_wrench(s) for s in range(8)])
    g, _, R = moved(g0, Qs0[0], 8, 3e3, 1e-3, 1.0)
    t = np.asarray(g.positions).mean(axis=0) - 1e-3 * (np.asarray(g0.positions) @ R.T).mean(axis=0)
    Qs = np.array(
        [np.concatenate([R @ q[:3], 1e-3 * (R @ q[3:]) + np.cross(t, R @ q[:3])]) for q in Qs0]
    )
    b = solve_batch(g, Qs, method=method)
    for j in range(len(Qs)):
        r = solve(g, Qs[j], method=method)
        assert b.status[j] == r.status.value and b.method[j] == r.method
        np.testing.assert_array_equal(b.forces[j], r.forces)
        assert bool(b.optimal_verified[j]) == r.optimal_verified


def test_fallback_answers_are_the_optimum_or_say_they_are_not():
    """Item 4: the fallback (forced here by max_iterations=0) answers with the optimum,
    checked independently by weak duality against the multiplier it returns; a valid
    answer that is not shown optimal says so in optimal_verified and its message."""
    verified = 0
    for seed in range(40):
        m = 3 + seed % 8
        g = H.make_grasp(Grasp, seed, m, H.KINDS[seed % len(H.KINDS)], engagement=seed % 2 == 0)
        Q = H.make_wrench(seed)
        r = solve(g, Q, method="optimal", max_iterations=0)
        check_answer(g, Q, r)
        if not r.converged:  # (infeasible: the kernel's start may already prove it)
            continue
        assert r.fallbacks == 1 and r.method == "clarabel"
        assert r.dual is not None
        gap = H.dual_bound_gap(g, Q, r.forces, r.dual)
        if r.optimal_verified:
            verified += 1
            assert gap <= 2 * exact.OPTIMALITY_RTOL, (seed, gap)
            ref = solve(g, Q, method="optimal")
            assert abs(r.force_norm - ref.force_norm) <= NORM_RTOL * ref.force_norm
        else:
            assert "NOT shown optimal" in r.message, r
    assert verified >= 20


def test_tiny_engagement_answers_are_valid_and_flagged_honestly():
    """Engagement ratios of 1e-8 (weight ratios 1e16): answers stay valid; when the
    duality gap of the multiplier cannot show optimality, optimal_verified is False."""
    rng = np.random.default_rng(8)
    flagged = 0
    for k in range(30):
        m = int(rng.integers(4, 9))
        g0 = H.make_grasp(Grasp, 700 + k, m, H.KINDS[k % len(H.KINDS)])
        s = 10.0 ** rng.uniform(-8.0, 0.0, size=m)
        s[0] = 1.0
        g = g0.with_engagement(s)
        Q = rng.uniform(-1.0, 1.0, 6)
        r = solve(g, Q, method="optimal")
        check_answer(g, Q, r)
        if r.converged and r.optimal_verified:
            assert H.dual_bound_gap(g, Q, r.forces, r.dual) <= 1e-6
        elif r.converged:
            flagged += 1
            assert r.method == "clarabel" and "NOT shown optimal" in r.message
    print(f"\n{flagged} of 30 valid but not shown optimal")


def test_two_contact_grasp_far_away_one_feasibility_decision():
    """Item 5: FLRS called infeasible (range test in its own normalized coordinates,
    tolerance 1e-9) wrenches that optimal solved.  A rank-5 grasp (two contacts) 1e4
    sizes away, wrenches in the range plus a component outside it of 1e-12 .. 1e-6:
    every method makes the same decision, and FLRS's certificates pass the exact
    solver's own standard."""
    g0 = Grasp([[1.0, 0, 0], [-1.0, 0, 0]], [[-1.0, 0, 0], [1.0, 0, 0]], 0.8)
    rng = np.random.default_rng(12)
    disagreements = []
    for k in range(60):
        inside = np.array(
            [
                rng.uniform(-1, 1),
                rng.uniform(-0.3, 0.3),
                rng.uniform(-0.3, 0.3),
                0.0,
                rng.uniform(-0.2, 0.2),
                rng.uniform(-0.2, 0.2),
            ]
        )
        Q0 = inside + np.array([0, 0, 0, 10.0 ** rng.uniform(-12, -6), 0, 0])
        g, Q, _ = moved(g0, Q0, k, 1e4, 10.0 ** rng.uniform(-3, 3), 1.0)
        flrs = solve(g, Q)
        opt = solve(g, Q, method="optimal")
        check_answer(g, Q, flrs)
        check_answer(g, Q, opt)
        if (flrs.status is Status.INFEASIBLE) != (opt.status is Status.INFEASIBLE):
            disagreements.append((k, flrs.status, opt.status))
        if flrs.status is Status.INFEASIBLE:
            assert exact.certificate_quality(g, Q, flrs.certificate)[0]
    assert not disagreements


def test_moment_about_the_centroid_is_accurate_near_and_far():
    """The wrench's moment about the grasp's centre, ``Q_m - c x Q_f``, against exact
    rational arithmetic: within the bound frame_wrench reports, and that bound is
    about eps of the result whether the centre is near (plain arithmetic) or 1e12 times
    the moment arm away (error-free products)."""
    from fractions import Fraction

    from flrs_core import _frame_kernel as frame_kernel

    rng = np.random.default_rng(4)
    for k in range(400):
        far = 10.0 ** rng.uniform(0, 12) if k % 2 else rng.uniform(0.1, 3.0)
        c = rng.normal(size=3) * far
        f = rng.normal(size=3) * 10.0 ** rng.uniform(-6, 6)
        arm = rng.normal(size=3)
        m = np.cross(c + arm, f)  # a moment about the origin of a force near c
        L = 2.0 ** int(rng.integers(-20, 20))
        Qn, bound = frame_kernel.to_frame(np.array(c), L, np.concatenate([f, m]))
        C = [Fraction(x) for x in c]
        F = [Fraction(x) for x in f]
        M = [Fraction(x) for x in m]
        cf = [C[1] * F[2] - C[2] * F[1], C[2] * F[0] - C[0] * F[2], C[0] * F[1] - C[1] * F[0]]
        exact_m = [(M[j] - cf[j]) / Fraction(L) for j in range(3)]
        err = sum(abs(Fraction(Qn[3 + j]) - exact_m[j]) for j in range(3))
        assert err <= Fraction(bound), (k, float(err), bound)
        size = float(sum(abs(x) for x in exact_m)) + float(np.abs(f).sum())
        assert bound <= 1e-12 * size, (k, bound, size)


def test_infeasible_far_away_keeps_its_certificate():
    """Found by the property test: a two-contact grasp 1e6 sizes from the origin, the
    wrench 8.5 % outside its range.  The kernel verified the certificate in the grasp's
    frame; in the object frame its force part is mostly c x d_m, and its rounding
    (2e-10 of it) made the re-check refuse it, so Clarabel answered not_converged.  The
    check now allows for the rounding of d itself."""
    g0 = H.make_grasp(Grasp, 1801, 2, "coplanar")
    Q0 = H.make_wrench(1801)
    assert solve(g0, Q0, method="optimal").status is Status.INFEASIBLE
    g, Q, _ = moved(g0, Q0, 1801, 1e6, 1.0, 1.0)
    for method in ("optimal", "auto", "flrs"):
        r = solve(g, Q, method=method)
        assert r.status is Status.INFEASIBLE, (method, r)
        check_answer(g, Q, r)
        assert exact.certificate_quality(g, Q, r.certificate)[0]

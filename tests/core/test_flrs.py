"""FLRS: the seed's numbers, the per-equation functions, and kernel == readable definition."""

from __future__ import annotations

import math

import _reliability_helpers as H
import numpy as np
import pytest
from _flrs_compare import compare_with_reference as _compare
from hypothesis import given, settings
from hypothesis import strategies as st

import flrs_core
from flrs_core import SEED_GRASPS, Grasp, Status, certify, friction_margin, solve
from flrs_core import flrs as F
from flrs_core.grasp import contact_frame, sphere_grasp

PLANAR = [
    np.array([math.cos(i * math.pi / 36), math.sin(i * math.pi / 36), 0, 0, 0, 0])
    for i in range(1, 73)
]


def two_contact(**kw):
    return Grasp([[1.0, 0, 0], [-1.0, 0, 0]], [[-1.0, 0, 0], [1.0, 0, 0]], 0.4, **kw)


Q2 = np.array([1.0, 1.0, 0, 0, 0, 0])


def assert_valid(grasp, Q, r):
    assert r.status is Status.CONVERGED, r.message
    ok, residual, margins, reason = certify(grasp, Q, r.forces)
    assert ok, reason
    assert residual <= 1e-9 * max(np.linalg.norm(Q), np.linalg.norm(r.forces))
    assert np.all(margins >= -1e-9 * np.linalg.norm(r.forces))


# --------------------------------------------------------------------------------------
# the seed's published numbers
# --------------------------------------------------------------------------------------
def test_two_contact_with_extrapolation_matches_seed():
    r = solve(two_contact(), Q2)
    assert r.iterations == 4  # the seed's "five iterations" counts the pseudoinverse start
    np.testing.assert_allclose(r.forces.ravel(), [-1.3, 0.5, 0, 2.3, 0.5, 0], atol=1e-3)
    assert_valid(two_contact(), Q2, r)


def test_two_contact_without_extrapolation_matches_seed():
    r = solve(two_contact(), Q2, extrapolate=False)
    assert r.iterations == 23  # the seed's "24 iterations"
    np.testing.assert_allclose(r.forces.ravel(), [-1.252, 0.5, 0, 2.252, 0.5, 0], atol=1e-3)
    assert_valid(two_contact(), Q2, r)


def test_two_contact_extrapolation_kicks_in_on_fourth_update():
    h = solve(two_contact(), Q2, history=True).history
    assert h["controlling"].tolist() == [0, 0, 0, 0]
    assert h["extrapolated"].tolist() == [False, False, False, True]


def test_two_contact_start_is_pseudoinverse():
    h = solve(two_contact(), Q2, history=True).history
    np.testing.assert_allclose(h["forces"][0].ravel(), [0.5, 0.5, 0, 0.5, 0.5, 0], atol=1e-15)


@pytest.mark.parametrize("m", [3, 4, 5])
def test_seed_planar_wrenches_converge(m):
    g = SEED_GRASPS[m]
    for Q in PLANAR:
        assert_valid(g, Q, solve(g, Q))


def test_seed_random_spatial_wrenches_converge_on_five_contacts():
    g = SEED_GRASPS[5]
    rng = np.random.default_rng(1996)
    for Q in rng.uniform(-1.0, 1.0, size=(72, 6)):
        assert_valid(g, Q, solve(g, Q))


@pytest.mark.parametrize("m", [3, 4, 5])
def test_analytic_weighting_converges_on_seed_examples(m):
    g = SEED_GRASPS[m]
    for Q in PLANAR:
        r = solve(g, Q, weighting="analytic", analytic_exponent=3)
        assert_valid(g, Q, r)
    # and it really is a different rule: the iterates differ from the fuzzy ones
    a = solve(g, PLANAR[10], weighting="analytic").forces
    b = solve(g, PLANAR[10]).forces
    assert not np.allclose(a, b)


def test_flrs_is_not_the_minimum_norm():
    # Nakamura's optimum is (-1.25, .5, 2.25, .5) (eq. 6.6); FLRS stops at (-1.3, ...)
    r = solve(two_contact(), Q2)
    assert r.force_norm > np.linalg.norm([-1.25, 0.5, 2.25, 0.5]) + 0.01


# --------------------------------------------------------------------------------------
# per-equation functions
# --------------------------------------------------------------------------------------
def _closest_on_cone_bruteforce(f_local, mu, dX):
    """Closest point of {x >= dX, ||(y, z)|| <= mu (x - dX)} by projection formula."""
    x, y, z = f_local
    rho = math.hypot(y, z)
    u = np.array([y, z]) / rho if rho > 0 else np.array([1.0, 0.0])
    # 2-D problem in the (x, rho) half plane: cone with half-angle atan(mu), apex (dX, 0)
    a = np.array([x - dX, rho])
    g = np.array([1.0, mu]) / math.hypot(1.0, mu)  # generator
    if mu * a[0] >= a[1]:
        p = a  # inside
    else:
        t = max(a @ g, 0.0)
        p = t * g
    return np.array([p[0] + dX, p[1] * u[0], p[1] * u[1]])


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(
    st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3), st.floats(0.1, 1.5), st.floats(0.0, 0.3)
)
def test_convergence_cone_error_is_the_shortest_path(fx, fy, fz, mu, dX):
    f = np.array([fx, fy, fz])
    if mu * (fx - dX) >= math.hypot(fy, fz):
        return  # only outside points get an error
    e = F.convergence_cone_error_local(f, mu, dX)
    target = f + e
    # on the convergence cone (eqs. 6.1-6.5)
    assert target[0] >= dX - 1e-12
    assert math.hypot(target[1], target[2]) == pytest.approx(mu * (target[0] - dX), abs=1e-9)
    # and the closest such point
    np.testing.assert_allclose(target, _closest_on_cone_bruteforce(f, mu, dX), atol=1e-9)


def test_cone_error_uses_transpose_for_nonsymmetric_frames():
    # a normal whose cf_ini frame is not symmetric: MATLAB's T*F would be wrong here
    n = np.array([0.0, -math.sqrt(0.5), -math.sqrt(0.5)])
    T = contact_frame(n)
    assert not np.allclose(T, T.T)
    g = Grasp([[0, 0.7, 0.7], [0, -0.7, -0.7]], [n, -n], 0.4)
    f = np.array([[0.3, 0.2, 0.1], [0.0, 0.0, 0.0]])
    errors, outside = F.contact_errors(g, f, 0.05)
    assert outside[0]
    # frame-free reference: decompose along n and the tangential direction of f
    fn = f[0] @ n
    ft = f[0] - fn * n
    local = np.array([fn, np.linalg.norm(ft), 0.0])
    e_local = F.convergence_cone_error_local(local, 0.4, 0.05)
    expected = e_local[0] * n + e_local[1] * ft / np.linalg.norm(ft)
    np.testing.assert_allclose(errors[0], expected, atol=1e-12)
    wrong = T @ F.convergence_cone_error_local(T @ f[0], 0.4, 0.05)  # f_sol.m's T_i * F
    assert not np.allclose(wrong, expected, atol=1e-3)


def test_cone_violation_matches_friction_margin_sign():
    rng = np.random.default_rng(3)
    n = np.array([0.0, 0.0, 1.0])
    for _ in range(200):
        f = rng.normal(size=3)
        margin = 0.4 * (f @ n) - np.linalg.norm(f - (f @ n) * n)
        if abs(margin) > 1e-9:
            assert F.is_outside(f, n, 0.4) == (margin < 0)


def test_stability_offset_moves_the_cone():
    n = np.array([1.0, 0, 0])
    f = np.array([1.0, 0.39, 0])  # inside the friction cone (mu = 0.4)...
    assert not F.is_outside(f, n, 0.4)
    assert F.is_outside(f, n, 0.4, offset=0.1)  # ...but not inside the stability cone


def test_stability_offset_from_disturbance_eq_a6():
    assert F.stability_offset_from_disturbance(0.2, 0.4) == pytest.approx(
        math.sqrt(1.16) / 0.4 * 0.2
    )
    # the offset cone tolerates any disturbance of norm a_c
    mu, a_c = 0.4, 0.2
    fc = F.stability_offset_from_disturbance(a_c, mu)
    n = np.array([1.0, 0, 0])
    rng = np.random.default_rng(0)
    for _ in range(200):
        f = np.array([fc, 0, 0]) + rng.uniform(0, 3) * np.array(
            [1.0, mu * math.cos(t := rng.uniform(0, 6.3)), mu * math.sin(t)]
        )
        d = rng.normal(size=3)
        d *= a_c / np.linalg.norm(d)
        assert not F.is_outside(f + d, n, mu, 0.0) or abs(F.cone_violation(f + d, n, mu)) < 1e-12


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(st.floats(-1.5, 1.5))
def test_triangular_membership_partition_of_unity(x):
    (a, b), (ga, gb) = F.triangular_membership(x)
    assert b == a + 1
    assert ga + gb == pytest.approx(1.0)
    assert 0.0 <= ga <= 1.0 and 0.0 <= gb <= 1.0
    c = F.INPUT_CENTERS
    if -1.0 <= x <= 1.0:
        assert ga * c[a] + gb * c[b] == pytest.approx(x)


def test_triangular_membership_ends_as_mem_edci():
    assert F.triangular_membership(-2.0) == ((0, 1), (1.0, 0.0))
    assert F.triangular_membership(1.0) == ((5, 6), (0.0, 1.0))
    assert F.triangular_membership(0.0) == ((3, 4), (1.0, 0.0))
    assert F.triangular_membership(0.4) == ((4, 5), pytest.approx((0.5, 0.5)))


def test_sugeno_weight_rule_base_corners():
    assert F.sugeno_weight(1.0, 1.0) == pytest.approx(1.0)
    assert F.sugeno_weight(-1.0, -1.0) == pytest.approx(-1.0)
    assert F.sugeno_weight(0.0, 0.0) == pytest.approx(0.0)
    assert F.sugeno_weight(1.0, -1.0) == pytest.approx(0.0)  # RB_ef(7,1) = 4
    assert F.sugeno_weight(0.6, 0.6) == pytest.approx(0.75)  # RB_ef(6,6) = 6
    assert F.sugeno_weight(0.6, 0.6, singletons=F.OUTPUT_SINGLETONS_C) == pytest.approx(0.5)
    # mid-way between PM and PL: rules (PM,PM)->6, (PM,PL), (PL,PM), (PL,PL)->7 fire at 0.5
    assert F.sugeno_weight(0.8, 0.8) == pytest.approx((0.75 * 0.5 + 1.0 * 1.5) / 2.0)


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(st.floats(-1, 1), st.floats(-1, 1))
def test_sugeno_weight_symmetric_and_bounded(a, b):
    w = F.sugeno_weight(a, b)
    assert w == pytest.approx(F.sugeno_weight(b, a), abs=1e-12)
    assert -1.0 <= w <= 1.0


def test_analytic_weights_eq_a7():
    d = np.array([[0.0, 0.6], [0.2, 0.0]])
    w = F.analytic_pair_weights(d, 3)
    assert w[0, 1] == w[1, 0] == pytest.approx(0.4**3)
    assert F.analytic_pair_weights(-d, 5)[0, 1] == pytest.approx(-(0.4**5))


def test_normalize_error_dots():
    d, c = F.normalize_error_dots(np.array([[0.0, -4.0], [2.0, 0.0]]))
    assert c == 4.0 and d.min() == -1.0
    d, c = F.normalize_error_dots(np.zeros((2, 2)))
    assert c == 1.0 and not d.any()


@pytest.mark.parametrize("m", [3, 4, 5])
def test_internal_force_increment_is_in_null_space(m):
    rng = np.random.default_rng(m)
    s = rng.uniform(0, 1, m)
    s[0] = 0.0
    g = SEED_GRASPS[m].with_engagement(s)
    w = rng.uniform(-1, 1, (m, m))
    w = w + w.T
    dF = F.internal_force_increment(g, w)
    np.testing.assert_allclose(g.grasp_matrix @ dF.ravel(), 0, atol=1e-12)
    assert not dF[0].any()  # disengaged: no internal force at all
    assert np.abs(dF).max() > 1e-3


def test_scale_factors_eq_5_54_and_6_7():
    dF = np.array([1.0, 2.0, 0.0])
    er = np.array([2.0, 1.0, 1.0])
    k = F.scale_factor(dF, er)
    ks = np.linspace(k - 1, k + 1, 2001)
    assert abs(ks[np.argmin([np.linalg.norm(x * dF - er) for x in ks])] - k) < 1e-3
    assert F.extrapolated_scale_factor(dF, er) == pytest.approx(6.0 / 4.0)


def test_controlling_contact_and_extrapolation_rule():
    dF = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    er = np.array([[0.5, 0, 0], [0, 2.0, 0], [0, 0, -3.0]])
    assert F.controlling_contact(dF, er) == 1
    assert F.controlling_contact(dF, -np.abs(er)) == -1
    assert not F.use_extrapolated_step(3, [2, 2, 2])
    assert F.use_extrapolated_step(4, [1, 2, 2, 2])
    assert not F.use_extrapolated_step(4, [2, 1, 2, 2])


def test_transitional_start_forces():
    g = SEED_GRASPS[5].with_engagement([1, 0.5, 1, 0, 0.25])
    Q = np.array([-0.707, -0.707, 0.1, 0, 0.1, 0])
    f = F.transitional_start_forces(g, Q)
    np.testing.assert_allclose(g.grasp_matrix @ f.ravel(), Q, atol=1e-12)
    assert not f[3].any()
    np.testing.assert_allclose(
        F.transitional_start_forces(SEED_GRASPS[5], Q).ravel(), SEED_GRASPS[5].pinv @ Q
    )


# --------------------------------------------------------------------------------------
# kernel == readable definition, step by step
# --------------------------------------------------------------------------------------


OPTION_SETS = [
    {},
    {"extrapolate": False},
    {"weighting": "analytic"},
    {"weighting": "analytic", "analytic_exponent": 3},
    {"stability_offset": 0.1},
    {"convergence_offset": 0.2},
    {"apply_c_max": True},
    {"output_singletons": F.OUTPUT_SINGLETONS_C},
    {"max_iterations": 3},
]


@pytest.mark.parametrize(
    "opts", OPTION_SETS, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "default"
)
def test_kernel_matches_reference_on_seed_grasps(opts):
    rng = np.random.default_rng(7)
    cases = [(two_contact(), Q2)]
    for m in (3, 4, 5):
        cases += [(SEED_GRASPS[m], PLANAR[i]) for i in (0, 17, 35, 50, 71)]
        cases += [(SEED_GRASPS[m], rng.uniform(-1, 1, 6)) for _ in range(3)]
    n_iter = 0
    for g, Q in cases:
        r, _ = _compare(g, Q, **opts)
        n_iter += r.iterations
    assert n_iter > 20  # the comparison covered real iterations


def test_kernel_matches_reference_with_appendix_a_features():
    g5 = SEED_GRASPS[5]
    Q = np.array([-0.707, -0.707, 0, 0, 0, 0])
    for s in ([1, 0, 1, 0, 0], [1, 0.3, 1, 0, 0], [1, 1, 1, 0.6, 0], [1, 1, 1, 1, 0.2]):
        _compare(g5.with_engagement(s), Q)
    gb = Grasp(g5.positions, g5.normals, 0.4, bidirectional=[False, True, False, False, False])
    for Q in PLANAR[::9]:
        _compare(gb, Q)
    gmu = Grasp(g5.positions, g5.normals, [0.3, 0.5, 0.4, 0.6, 0.35])
    for Q in PLANAR[::9]:
        _compare(gmu, Q, stability_offset=0.05)


#: An asymmetric rule base: RB_ef with the upper triangle moved one set up (so that
#: rule_base[a, b] != rule_base[b, a]), with custom centres, singletons and areas.
ASYMMETRIC = dict(
    rule_base=np.tril(F.RULE_BASE) + np.triu(np.clip(F.RULE_BASE + 1, 1, 7), 1),
    input_centers=np.array([-1.0, -0.7, -0.3, 0.0, 0.1, 0.5, 1.0]),
    output_singletons=np.array([-1.0, -0.6, -0.3, 0.0, 0.25, 0.8, 1.0]),
    output_areas=np.array([1.0, 2.0, 1.0, 0.5, 1.0, 3.0, 1.0]),
)


def test_asymmetric_rule_base_orientation_by_hand():
    """rule_base[a, b]: a = set of er_dot_ij (row), b = set of er_dot_ji (column), as
    f_sol.m's RB_ef(mf_ERd(jj, l), mf_ERd(ii, k)) with jj = (i-1) n + j indexing
    ER_dot(jj) = e_I(:, jj) . ER_f(:, i) = er_dot_ij (seed appendix B)."""
    rb = np.full((7, 7), 4)
    rb[6, 3] = 7  # er_dot_ij PL, er_dot_ji Z -> PL (+1)
    rb[3, 6] = 1  # er_dot_ij Z, er_dot_ji PL -> NL (-1)
    assert F.sugeno_weight(1.0, 0.0, rule_base=rb) == 1.0
    assert F.sugeno_weight(0.0, 1.0, rule_base=rb) == -1.0
    # half way: er_dot_ij = 0.8 is 0.5 PM + 0.5 PL, er_dot_ji = 0 is Z: the rules
    # (PM, Z) -> 4 (0.0) and (PL, Z) -> 7 (1.0) fire at 0.5 each: weight 0.5
    assert F.sugeno_weight(0.8, 0.0, rule_base=rb) == pytest.approx(0.5)
    # fuzzy_pair_weights reads er_dot[i, j] as the row input for the pair i < j
    d = np.array([[0.0, 1.0], [0.0, 0.0]])
    assert F.fuzzy_pair_weights(d, rule_base=rb)[0, 1] == 1.0
    assert F.fuzzy_pair_weights(d.T, rule_base=rb)[0, 1] == -1.0
    # and so does the kernel, by hand on the two-contact example's first update: the
    # start f = (0.5, 0.5, 0) at both contacts gives er_0 = (-0.55, -0.5, 0) (region C:
    # the apex) and er_1 = (0.708 / 1.16 - 0.5, ...); e_01 = -x, e_10 = +x, so
    # er_dot_01 = 0.55 -> 1 and er_dot_10 = 0.1103 / 0.55 = 0.2006 after normalization.
    # A rule base whose output is the row's set gives w = singleton at er_dot_01 = 1.0;
    # its transpose (output = the column's set) interpolates at er_dot_10 in [0.2, 0.6].
    row = np.repeat(np.arange(1, 8)[:, None], 7, axis=1)
    x = (0.708 / 1.16 - 0.5) / 0.55
    expected_t = ((0.6 - x) * 0.35 + (x - 0.2) * 0.75) / 0.4
    w = solve(two_contact(), Q2, history=True, rule_base=row).history["weights"][0]
    wt = solve(two_contact(), Q2, history=True, rule_base=row.T).history["weights"][0]
    assert w[0, 1] == pytest.approx(1.0, abs=1e-12)
    assert wt[0, 1] == pytest.approx(expected_t, abs=1e-12)
    assert F.sugeno_weight(1.0, x, rule_base=row) == pytest.approx(1.0)
    assert F.sugeno_weight(1.0, x, rule_base=row.T) == pytest.approx(expected_t)


def test_kernel_matches_reference_with_asymmetric_rule_base():
    rb = ASYMMETRIC["rule_base"]
    assert np.any(rb != rb.T)
    n_iter = 0
    differs = False
    for m in (3, 4, 5):
        for Q in PLANAR[::7]:
            r, _ = _compare(SEED_GRASPS[m], Q, **ASYMMETRIC)
            n_iter += r.iterations
            sym = solve(
                SEED_GRASPS[m], Q, **dict(ASYMMETRIC, rule_base=np.tril(rb) + np.tril(rb, -1).T)
            )
            differs |= not np.array_equal(r.forces, sym.forces)
    assert n_iter > 50
    assert differs  # the orientation mattered on these cases


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(st.integers(0, 2**32 - 1), st.integers(3, 6))
def test_kernel_matches_reference_on_random_grasps(seed, m):
    rng = np.random.default_rng(seed)
    az = rng.uniform(-180, 180, m)
    el = rng.uniform(-80, 80, m)
    try:
        g = sphere_grasp(az, el, radius=rng.uniform(0.05, 2.0), friction=rng.uniform(0.2, 1.0))
    except flrs_core.FLRSInputError:
        return
    Q = rng.uniform(-1, 1, 6)
    _compare(g, Q, max_iterations=12)


# --------------------------------------------------------------------------------------
# appendix A
# --------------------------------------------------------------------------------------
def test_transitional_contacts_example_a11():
    """Contacts 2, 4, 5 (1-based) engaged in turn, 10 steps each (appendix A.1.1)."""
    g5 = SEED_GRASPS[5]
    Q = np.array([-0.707, -0.707, 0, 0, 0, 0])
    s = np.array([1.0, 0, 1.0, 0, 0])
    prev = solve(g5.with_engagement(s), Q)
    assert_valid(g5.with_engagement(s), Q, prev)
    for c in (1, 3, 4):
        for step in range(1, 11):
            s[c] = step / 10
            g = g5.with_engagement(s)
            r = solve(g, Q)
            assert_valid(g, Q, r)
            np.testing.assert_allclose(g.grasp_matrix @ r.forces.ravel(), Q, atol=1e-12)
            off = s == 0.0
            assert not r.forces[off].any()  # exactly zero force when disengaged
            assert np.abs(r.forces - prev.forces).max() < 0.25 * np.linalg.norm(Q)  # no jumps
            prev = r
    # seed grasp 3 with its first contact barely engaged (the review's case): W_e has full
    # rank, so this is never "infeasible"; the start makes W F = Q to rounding
    Q3 = np.array([0.3, -0.5, 0.2, 0.1, -0.2, 0.3])
    for s0 in (1e-2, 1e-5, 1e-8, 1e-12):
        g3 = SEED_GRASPS[3].with_engagement([s0, 1, 1])
        for Qc in [Q3] + PLANAR[::12]:
            r = solve(g3, Qc, history=True)
            assert r.status is not Status.INFEASIBLE, (s0, r.message)
            if r.converged:
                assert not H.validity_problems(g3, Qc, r.forces, r.friction_margin)
            F0 = r.history["forces"][0]
            assert np.linalg.norm(g3.grasp_matrix @ F0.ravel() - Qc) <= 1e-13 * max(
                np.linalg.norm(F0), 1.0
            )
    # continuous at the moment of engagement: s -> 0+ gives the s = 0 forces
    f0 = solve(g5.with_engagement([1, 0, 1, 0, 0]), Q).forces
    for eps in (1e-9, 1e-6):
        fe = solve(g5.with_engagement([1, eps, 1, 0, 0]), Q).forces
        assert np.abs(fe - f0).max() < 100 * eps
        assert np.linalg.norm(fe[1]) < 10 * eps


def test_transitional_start_is_continuous_in_s():
    g5 = SEED_GRASPS[5]
    Q = np.array([-0.707, -0.707, 0.2, 0.1, 0, 0])
    base = np.array([1.0, 1.0, 1.0, 0.5, 0.5])
    f = F.transitional_start_forces(g5.with_engagement(base), Q)
    for ds in (1e-4, 1e-6):
        b = base.copy()
        b[3] += ds
        assert np.abs(F.transitional_start_forces(g5.with_engagement(b), Q) - f).max() < 10 * ds


@pytest.mark.parametrize("m", [3, 5])
def test_stability_offset_margins_grow(m):
    g = SEED_GRASPS[m]
    mu = 0.4
    previous = None
    for fc in (0.0, 0.1, 0.3):
        margins = []
        for Q in PLANAR[::6]:
            r = solve(g, Q, stability_offset=fc)
            assert_valid(g, Q, r)
            # inside the stability cone: mu (n.f - f_c) >= ||f_t||  ->  margin >= mu f_c
            assert r.friction_margin.min() >= mu * fc - 1e-9
            margins.append(r.friction_margin.min())
        mean = float(np.mean(margins))
        if previous is not None:
            assert mean > previous
        previous = mean


def test_stability_offset_zero_wrench_squeezes():
    g = SEED_GRASPS[3]
    r = solve(g, np.zeros(6), stability_offset=0.1)
    assert r.converged and r.iterations > 0
    assert r.friction_margin.min() >= 0.04 - 1e-9


def test_bidirectional_contact_may_leave_its_cone():
    g = two_contact(bidirectional=[True, False])
    r = solve(g, Q2)
    assert_valid(g, Q2, r)
    raw = friction_margin(two_contact(), r.forces)
    assert raw[0] < -0.1  # outside what would be its cone
    assert np.isinf(r.friction_margin[0])
    # it needed less internal force than the all-unidirectional grasp
    assert r.force_norm < solve(two_contact(), Q2).force_norm - 0.5
    # both bidirectional: the pseudoinverse answer, no iteration at all
    both = solve(two_contact(bidirectional=[True, True]), Q2)
    assert both.converged and both.iterations == 0
    assert solve(two_contact(), Q2).iterations == 4


def test_bidirectional_error_is_zero():
    g = two_contact(bidirectional=[True, False])
    errors, outside = F.contact_errors(g, np.array([[0.5, 0.5, 0], [0.5, 0.5, 0]]))
    assert not errors[0].any() and not outside[0]
    assert outside[1] and errors[1].any()


def test_c_max_reported_and_applied():
    r = solve(two_contact(), Q2, history=True)
    h = r.history
    assert r.c_max == pytest.approx(h["c_max"][-1]) and np.isfinite(r.c_max) and r.c_max > 0
    assert np.any(h["steps"] > h["c_max"])  # the seed's C_max is exceeded, but not applied
    ra = solve(two_contact(), Q2, history=True, apply_c_max=True)
    ha = ra.history
    assert ra.converged
    assert np.all(ha["steps"] <= ha["c_max"] * (1 + 1e-12))
    assert ra.iterations != r.iterations
    for m in (3, 4, 5):
        for Q in PLANAR[::4]:
            assert_valid(SEED_GRASPS[m], Q, solve(SEED_GRASPS[m], Q, apply_c_max=True))


def test_c_max_formula():
    w = np.array([[0.0, 0.5], [0.5, 0.0]])
    d = np.array([[0.0, 1.0], [0.6, 0.0]])
    mu = 0.4
    expect = 2.0 * (1 + mu**2) ** 3 / (2 * mu**2) * (0.5 * 1.0 + 0.5 * 0.6) / (0.25 + 0.25)
    assert F.convergence_bound(w, d, 2.0, mu) == pytest.approx(expect)
    assert F.convergence_bound(np.zeros((2, 2)), d, 1.0, mu) == math.inf


# --------------------------------------------------------------------------------------
# stop conditions and degenerate cases
# --------------------------------------------------------------------------------------
def test_zero_wrench_converges_with_zero_iterations():
    for m in (3, 4, 5):
        r = solve(SEED_GRASPS[m], np.zeros(6))
        assert r.converged and r.iterations == 0
        assert not r.forces.any()
        np.testing.assert_array_equal(r.friction_margin, 0.0)


def test_iteration_cap_reports_not_converged_with_last_iterate():
    r = solve(two_contact(), Q2, max_iterations=2)
    assert r.status is Status.NOT_CONVERGED and not r.converged
    assert r.iterations == 2
    assert "iteration limit" in r.message
    np.testing.assert_allclose(two_contact().grasp_matrix @ r.forces.ravel(), Q2, atol=1e-12)
    assert not certify(two_contact(), Q2, r.forces)[0]
    r0 = solve(two_contact(), Q2, max_iterations=0)
    assert r0.iterations == 0 and r0.status is Status.NOT_CONVERGED
    np.testing.assert_allclose(r0.forces.ravel(), two_contact().pinv @ Q2)


def test_stall_no_controlling_contact():
    # both normals along -x: the squeeze helps one contact exactly as it hurts the other
    g = Grasp([[1.0, 0, 0], [-1.0, 0, 0]], [[-1.0, 0, 0], [-1.0, 0, 0]], 0.4)
    r = solve(g, np.array([0, 0, 1.0, 0, 0, 0]))
    assert r.status is Status.NOT_CONVERGED
    assert r.iterations == 0 and "stalled" in r.message and "dF" in r.message


def test_stall_all_error_dots_zero():
    # errors perpendicular to the only internal force direction
    g = Grasp([[1.0, 0, 0], [-1.0, 0, 0]], [[0, 1.0, 0], [0, 1.0, 0]], 0.4)
    r = solve(g, np.array([0, 0, 1.0, 0, 0, 0]))
    assert r.status is Status.NOT_CONVERGED
    assert r.iterations == 0 and "er_dot" in r.message


def test_wrench_outside_range_is_infeasible_with_certificate():
    g = two_contact()
    Q = np.array([0, 0, 0, 1.0, 0, 0])  # moment about the line through both contacts
    r = solve(g, Q)
    assert r.status is Status.INFEASIBLE and r.iterations == 0
    d = r.certificate
    assert d @ Q > 0.5
    np.testing.assert_allclose(g.grasp_matrix.T @ d, 0, atol=1e-12)
    assert not H.range_certificate_problems(g, Q, d)


def test_disengaged_contacts_cannot_make_the_wrench():
    g = SEED_GRASPS[5].with_engagement([1, 0, 1, 0, 0])
    Q = np.array([0, 0, 0, 1.0, 0, 0])
    r = solve(g, Q)
    assert r.status is Status.INFEASIBLE
    assert not H.range_certificate_problems(g, Q, r.certificate)
    assert not H.certificate_problems(g, Q, r.certificate)
    assert not r.forces[[1, 3, 4]].any()
    b = flrs_core.solve_batch(g, Q[None])
    np.testing.assert_array_equal(b.certificates[0], r.certificate)


def test_small_engagement_is_never_called_infeasible():
    """The range test ran on F0 = S W_s# Q, whose residual is pinv rounding of
    cond(W_s) ~ 1/s: 1e-8 relative for s = 1e-8, and FLRS said INFEASIBLE with a
    certificate that proved nothing (max |W_i^T d| / |d| = 0.85)."""
    g = SEED_GRASPS[3].with_engagement([1e-8, 1, 1])
    Q = np.array([0.3, -0.5, 0.2, 0.1, -0.2, 0.3])
    assert solve(g, Q).status is not Status.INFEASIBLE
    rng = np.random.default_rng(2)
    claims = 0
    for _ in range(400):
        m = int(rng.integers(2, 7))
        P = rng.normal(size=(m, 3)) * 10 ** rng.uniform(-3, 3)
        N = -P / np.linalg.norm(P, axis=1)[:, None] + 0.5 * rng.normal(size=(m, 3))
        s = np.where(rng.random(m) < 0.4, rng.choice([0.0, 1e-12, 1e-8, 1e-5, 0.5], size=m), 1.0)
        try:
            g = Grasp(P, N, 0.5, engagement=s)
        except flrs_core.FLRSInputError:
            continue
        Q = rng.uniform(-1, 1, 6)
        r = solve(g, Q)
        if r.status is Status.INFEASIBLE:
            claims += 1
            assert not H.in_engaged_range(g, Q), (s, r.message)
            assert not H.range_certificate_problems(g, Q, r.certificate), (s, r.message)
            assert not H.certificate_problems(g, Q, r.certificate)
        elif not H.in_engaged_range(g, Q, rtol=1e-6):
            raise AssertionError(f"outside the range but {r.status}: {r.message}")
    assert claims > 20  # real range deficiencies (two contacts, disengaged ones) were met


@pytest.mark.parametrize("scale", [1e3, 1e12, 1e16, 1e20])
def test_contacts_far_from_the_origin_are_not_infeasible(scale):
    """||W F0 - Q|| grows with |p| (moments of 1e12 m): the old range test called a
    pure force on seed grasp 3 scaled by 1e12 infeasible."""
    g0 = SEED_GRASPS[3]
    grasps = [Grasp(g0.positions * scale, g0.normals)]
    if scale <= 1e12:  # beyond, an offset makes the unit-sphere contacts coincide
        grasps.append(Grasp(g0.positions + [scale, 0, 0], g0.normals))
    for g in grasps:
        for Q in (np.array([1.0, 0, 0, 0, 0, 0]), PLANAR[5]):
            r = solve(g, Q)
            assert r.status is not Status.INFEASIBLE, r.message
            if r.converged:
                assert not H.validity_problems(g, Q, r.forces, r.friction_margin)
    # and a genuinely unreachable wrench far away is still infeasible, with a certificate
    g2 = Grasp(two_contact().positions * scale, two_contact().normals)
    Q = np.array([0, 0, 0, 1.0, 0, 0])  # moment about the (shifted) contact axis...
    Q[:3] = 0.0
    r = solve(g2, Q)
    # ...about the origin it is the same free moment: outside range(W) at any offset
    assert r.status is Status.INFEASIBLE, r.message
    assert not H.range_certificate_problems(g2, Q, r.certificate)


def test_start_satisfies_the_wrench_for_small_engagement():
    """One refinement step F0 += M (Q - W F0): W F0 = Q to rounding although
    cond(W_s) ~ 1/s; disengaged contacts stay exactly zero."""
    Q = np.array([0.3, -0.5, 0.2, 0.1, -0.2, 0.3])
    for s0 in (1e-5, 1e-8, 1e-10, 1e-12):
        g = SEED_GRASPS[5].with_engagement([s0, 1, 3 * s0, 1, 0])
        F0 = F.transitional_start_forces(g, Q)
        assert np.linalg.norm(g.grasp_matrix @ F0.ravel() - Q) <= 1e-14 * max(
            np.linalg.norm(F0), 1.0
        )
        assert not F0[4].any()
        h = solve(g, Q, history=True, max_iterations=0).history
        np.testing.assert_allclose(h["forces"][0], F0, rtol=0, atol=1e-12 * np.abs(F0).max())


def test_every_tolerance_and_limit_is_the_one_of_constants():
    """Each module that uses a shared tolerance or limit holds the very object of
    flrs_core.constants (no copy that could drift), under its documented name."""
    from flrs_core import (
        _dual_kernel,
        _flrs_kernel,
        _grasp_kernel,
        _validation,
        constants,
        exact,
        grasp,
        result,
    )

    C = constants
    uses = {
        "WRENCH_RTOL": [_flrs_kernel, result, _grasp_kernel],
        "CONE_ATOL": [_flrs_kernel, result, _grasp_kernel],
        "RANGE_RTOL": [_flrs_kernel, F],
        "RANK_RTOL": [F, _grasp_kernel],
        "WEIGHT_NOISE": [_flrs_kernel, F],
        "ER_DOT_NOISE": [_flrs_kernel, F],
        "MAGNITUDE_LIMIT": [_validation, _grasp_kernel],
        "COINCIDENT_TOLERANCE": [grasp, _grasp_kernel],
        "HISTORY_BYTES_LIMIT": [_validation],
        "CERTIFICATE_TOL": [exact, _grasp_kernel],
        "OPTIMALITY_RTOL": [exact],
        "DEFAULT_TOL": [exact],
    }
    for name, modules in uses.items():
        for mod in modules:
            assert getattr(mod, name) is getattr(C, name), (mod.__name__, name)
    # the same values under the names the kernels and the nodes use
    assert _flrs_kernel.WRENCH_LIMIT is C.MAGNITUDE_LIMIT
    assert exact.NULL_TOL is C.RANGE_RTOL and _dual_kernel.NULL_TOL is C.RANGE_RTOL


def test_weight_noise_is_dropped():
    d = np.array([[0.0, 1.0], [-1.0 + 2.0**-52, 0.0]])
    raw = F.sugeno_weight(d[0, 1], d[1, 0])
    assert 0.0 < abs(raw) < 1e-12  # the inference leaks rounding noise...
    assert F.fuzzy_pair_weights(d)[0, 1] == 0.0  # ...which is not used as a weight

"""The exact solver (dual semismooth Newton kernel) on the contact model of issue 14:
normal force bounds, soft fingers and bounded bi-directional contacts.

References written here, independent of flrs_core's code: a Clarabel formulation of the
minimum-norm problem in the object frame with object-frame force variables, the support
function of the admissible set in closed form (itself checked against Clarabel), and
numerical projections (Clarabel) with finite differences for the kernel's Jacobians.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import flrs_core
from flrs_core import _dual_kernel as kern
from flrs_core import _model_layout as layout
from flrs_core import exact
from flrs_core.api import solve, solve_batch
from flrs_core.errors import FLRSInputError
from flrs_core.grasp import Grasp
from flrs_core.result import Status, certify

TWO = dict(positions=[[1.0, 0, 0], [-1.0, 0, 0]], normals=[[-1.0, 0, 0], [1.0, 0, 0]])
FOUR = dict(
    positions=[[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]],
    normals=[[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0], [0, 1.0, 0]],
)


# ----------------------------------------------------------------------------------
# Independent references
# ----------------------------------------------------------------------------------
def _tangents(n):
    a = np.cross(n, [0.48, -0.6, 0.64] if abs(n[1]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    return a, np.cross(n, a)


def _clarabel_settings(tol=1e-11):
    import clarabel

    s = clarabel.DefaultSettings()
    s.verbose = False
    s.max_iter = 400
    for name in ("tol_feas", "tol_gap_abs", "tol_gap_rel", "tol_infeas_abs", "tol_infeas_rel"):
        setattr(s, name, tol)
    return s


def reference_min_norm(g, Q, shift=0.0, weights=None):
    """``(status, F (m, 3), tau (m,))``: minimize ``sum_i w_i (||f_i||^2 + s_i^2)`` over
    object-frame forces ``f_i`` and ``s_i = tau_i / gamma_i`` subject to ``sum f_i = Q_f``,
    ``sum p_i x f_i + gamma_i s_i n_i = Q_m``, ``||f_t|| <= mu (f_n - c s)``,
    ``|s_i| <= f_n - c s``, ``lo <= f_n <= hi`` (cone contacts), ``||f|| <= hi``
    (bi-directional), ``f = 0`` when disengaged.  ``w_i = weights_i / s_i^2``."""
    import clarabel
    import scipy.sparse as sp

    m = g.m
    nv = 4 * m
    on = g.engagement > 0
    wts = np.ones(m) if weights is None else np.asarray(weights, float)
    diag = np.ones(nv)
    Aeq = np.zeros((6, nv))
    nonneg, nb, socs, sb, sizes, zero_rows = [], [], [], [], [], []
    for i in range(m):
        p, n = g.positions[i], g.normals[i]
        gam = g.torsional_friction[i]
        w = wts[i] / g.engagement[i] ** 2 if on[i] else 1.0
        diag[4 * i : 4 * i + 4] = w
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1.0
            Aeq[k, 4 * i + k] = 1.0
            Aeq[3:, 4 * i + k] = np.cross(p, e)
        Aeq[3:, 4 * i + 3] = gam * n
        if not on[i]:
            for k in range(4):
                r = np.zeros(nv)
                r[4 * i + k] = 1.0
                zero_rows.append(r)
            continue
        if gam == 0.0:
            r = np.zeros(nv)
            r[4 * i + 3] = 1.0
            zero_rows.append(r)
        hi = g.max_normal_force[i]
        if g.bidirectional[i]:
            if math.isfinite(hi):
                blk = np.zeros((4, nv))
                for k in range(3):
                    blk[1 + k, 4 * i + k] = -1.0
                socs.append(blk)
                sb.append(np.array([hi, 0, 0, 0]))
                sizes.append(4)
            continue
        apex = shift * g.engagement[i]

        def row(fn_coef, s_coef, b):
            r = np.zeros(nv)
            r[4 * i : 4 * i + 3] = fn_coef * n
            r[4 * i + 3] = s_coef
            nonneg.append(r)
            nb.append(b)

        row(-1.0, 0.0, -max(g.min_normal_force[i], apex))  # f_n >= lo'
        if math.isfinite(hi):
            row(1.0, 0.0, hi)  # f_n <= hi
        if gam > 0.0:
            row(-1.0, 1.0, -apex)  # s <= f_n - c s
            row(-1.0, -1.0, -apex)  # -s <= f_n - c s
        t1, t2 = _tangents(n)
        blk = np.zeros((3, nv))
        blk[0, 4 * i : 4 * i + 3] = -g.friction[i] * n
        blk[1, 4 * i : 4 * i + 3] = -t1
        blk[2, 4 * i : 4 * i + 3] = -t2
        socs.append(blk)
        sb.append(np.array([-g.friction[i] * apex, 0, 0]))
        sizes.append(3)
    scale = max(np.abs(Q).max(), 1.0)
    A = [Aeq] + ([np.array(zero_rows)] if zero_rows else [])
    b = [Q / scale] + ([np.zeros(len(zero_rows))] if zero_rows else [])
    cones = [clarabel.ZeroConeT(6 + len(zero_rows))]
    if nonneg:
        A.append(np.array(nonneg))
        b.append(np.array(nb) / scale)
        cones.append(clarabel.NonnegativeConeT(len(nonneg)))
    for blk, bb, k in zip(socs, sb, sizes):
        A.append(blk)
        b.append(bb / scale)
        cones.append(clarabel.SecondOrderConeT(k))
    sol = clarabel.DefaultSolver(
        sp.diags(diag / diag.min(), format="csc"),
        np.zeros(nv),
        sp.csc_matrix(np.vstack(A)),
        np.concatenate(b),
        cones,
        _clarabel_settings(),
    ).solve()
    x = scale * np.asarray(sol.x).reshape(m, 4)
    return str(sol.status), x[:, :3].copy(), x[:, 3] * g.torsional_friction


def support(g, d, shift=0.0, ceiling=math.inf):
    """``sup {d.(W F + sum_i (0, tau_i n_i)) : (F, tau) admissible}`` in closed form
    (object frame): per cone contact, with ``y = W_i^T d`` and ``k = mu ||y_t|| + gamma
    |n.d_m|``, the largest ``f_n y_n + (f_n - c s) k`` over ``f_n in [lo', hi]``; a
    bi-directional contact ``hi ||y||``.  Infinite ceilings are replaced by ``ceiling``."""
    total = 0.0
    for i in range(g.m):
        if g.engagement[i] == 0.0:
            continue
        y = d[:3] + np.cross(d[3:], g.positions[i])
        hi = min(g.max_normal_force[i], ceiling)
        if g.bidirectional[i]:
            if np.linalg.norm(y) > 0:
                total += hi * np.linalg.norm(y)  # inf without a ceiling
            continue
        n = g.normals[i]
        yn = y @ n
        k = g.friction[i] * np.linalg.norm(y - yn * n) + g.torsional_friction[i] * abs(n @ d[3:])
        apex = shift * g.engagement[i]
        lo = max(g.min_normal_force[i], apex)
        if yn + k > 0:
            total += math.inf if math.isinf(hi) else hi * yn + (hi - apex) * k
        else:
            total += lo * yn + (lo - apex) * k
    return total


def assert_certified_infeasible(g, Q, r, shift=0.0):
    """``r`` INFEASIBLE with a unit certificate d whose ``d.Q`` beats the support
    function (up to 1e-9 of the scale, for the unbounded directions: see below)."""
    assert r.status is Status.INFEASIBLE, r.message
    d = np.asarray(r.certificate)
    assert np.isclose(np.linalg.norm(d), 1.0)
    assert exact.certificate_quality(g, Q, d, shift)[0]
    sig = support(g, d, shift)
    if math.isinf(sig):
        # an approximate certificate, off the polar of an unbounded contact's recession
        # cone by rounding: it must rule out every assignment whose normal forces stay
        # below 1e8 times the force scale
        scale = max(np.linalg.norm(Q), shift, np.max(g.min_normal_force), 1e-300)
        sig = support(g, d, shift, ceiling=1e8 * scale)
    assert d @ Q > sig, (d @ Q, sig)


def random_model_grasp(rng, m, shape_scale=1.0):
    """A random grasp with bounds and soft fingers mixed (some contacts plain)."""
    P = rng.normal(size=(m, 3))
    P /= np.linalg.norm(P, axis=1)[:, None]
    N = -P + 0.4 * rng.normal(size=(m, 3))
    N /= np.linalg.norm(N, axis=1)[:, None]
    lo = rng.uniform(0.0, 0.3, m) * (rng.random(m) < 0.5)
    hi = np.where(rng.random(m) < 0.6, rng.uniform(1.5, 4.0, m), np.inf)
    gamma = rng.uniform(0.0, 0.1, m) * (rng.random(m) < 0.6)
    return Grasp(
        P * shape_scale,
        N,
        rng.uniform(0.3, 0.9, m),
        min_normal_force=lo,
        max_normal_force=hi,
        torsional_friction=gamma * shape_scale,
    )


def assert_agrees(F, tau, Fr, taur):
    """The kernel's answer and the reference's: the norms of ``(F, tau)`` within 1e-6
    relative (the floor of issue 14), the vectors within 1e-5 (an interior point stopped
    at a duality gap of 1e-11 is accurate to about its square root in the variables)."""
    x, xr = np.r_[np.ravel(F), tau], np.r_[np.ravel(Fr), taur]
    nr = np.linalg.norm(xr)
    assert abs(np.linalg.norm(x) - nr) <= 1e-6 * nr, (np.linalg.norm(x), nr)
    assert np.linalg.norm(x - xr) <= 1e-5 * nr, np.linalg.norm(x - xr) / nr


def _wrench(g, r):
    """``W F + sum_i (0, tau_i n_i)`` of a result (object frame)."""
    w = g.grasp_matrix @ np.asarray(r.forces).reshape(-1)
    w[3:] += r.torques @ g.normals
    return w


def assert_admissible(g, r, shift=0.0, tol=1e-9):
    scale = max(np.linalg.norm(r.forces), 1.0)
    for i in range(g.m):
        f, n = r.forces[i], g.normals[i]
        fn = f @ n
        if g.engagement[i] == 0:
            assert np.linalg.norm(f) == 0 and r.torques[i] == 0
            continue
        if g.bidirectional[i]:
            assert np.linalg.norm(f) <= g.max_normal_force[i] + tol * scale
            continue
        apex = shift * g.engagement[i]
        assert np.linalg.norm(f - fn * n) <= g.friction[i] * (fn - apex) + tol * scale
        assert fn >= g.min_normal_force[i] - tol * scale
        assert fn <= g.max_normal_force[i] + tol * scale
        assert abs(r.torques[i]) <= g.torsional_friction[i] * (fn - apex) + tol * scale


# ----------------------------------------------------------------------------------
# The projection and its generalized Jacobian
# ----------------------------------------------------------------------------------
def _numeric_projection(mu, c, lo, hi, gamma, n, z, zs):
    """Clarabel: argmin ||(f, s) - (z, zs)|| over the contact's set."""
    import clarabel
    import scipy.sparse as sp

    soft = gamma > 0
    nv = 4 if soft else 3
    t1, t2 = _tangents(n)
    A, b = [], []
    nn = np.r_[n, 0.0][:nv]
    A.append(-nn)
    b.append(-max(lo, c))
    if math.isfinite(hi):
        A.append(nn)
        b.append(hi)
    if soft:
        A.append(-np.r_[n, -1.0])
        b.append(-c)
        A.append(-np.r_[n, 1.0])
        b.append(-c)
    k = len(A)
    A += [-mu * nn, -np.r_[t1, 0][:nv], -np.r_[t2, 0][:nv]]
    b += [-mu * c, 0.0, 0.0]
    sol = clarabel.DefaultSolver(
        sp.identity(nv, format="csc"),
        -np.r_[z, zs][:nv],
        sp.csc_matrix(np.array(A)),
        np.array(b),
        [clarabel.NonnegativeConeT(k), clarabel.SecondOrderConeT(3)],
        _clarabel_settings(1e-12),
    ).solve()
    x = np.asarray(sol.x)
    return x[:3], (x[3] if soft else 0.0)


def _random_contact(rng):
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    mu = rng.uniform(0.2, 1.2)
    c = float(rng.choice([0.0, rng.uniform(0, 0.5)]))
    lo = float(rng.choice([0.0, rng.uniform(0, 2)]))
    hi = float(rng.choice([math.inf, max(lo, c) + rng.uniform(0.01, 3)]))
    gamma = float(rng.choice([0.0, rng.uniform(0.01, 1)]))
    return mu, c, lo, hi, gamma, n


def _in_set(mu, c, lo, hi, gamma, n, f, s, tol):
    fn = f @ n
    ok = fn >= max(lo, c) - tol and fn <= hi + tol
    ok = ok and np.linalg.norm(f - fn * n) <= mu * (fn - c) + tol
    return ok and (gamma == 0 or abs(s) <= fn - c + tol)


def test_projection_is_the_nearest_point_of_the_contact_set():
    """Against Clarabel's projection: in the set, and never farther from z (Clarabel's
    own answer is feasible to its tolerance and at least as far)."""
    rng = np.random.default_rng(5)
    agree = 0
    for _ in range(600):
        mu, c, lo, hi, gamma, n = _random_contact(rng)
        z = rng.normal(size=3) * 2
        zs = float(rng.normal() * 2)
        f, s, _ = kern.model_projection(mu, c, lo, hi, gamma, n, z, zs)
        assert _in_set(mu, c, lo, hi, gamma, n, f, s, 1e-12)
        fr, sr = _numeric_projection(mu, c, lo, hi, gamma, n, z, zs)
        zz = np.r_[z, zs if gamma > 0 else 0.0]
        mine = np.linalg.norm(np.r_[f, s] - zz)
        ref = np.linalg.norm(np.r_[fr, sr] - zz)
        assert mine <= ref + 1e-8
        agree += np.linalg.norm(np.r_[f - fr, s - sr]) <= 1e-6 * (1 + np.linalg.norm(zz))
    assert agree >= 590  # Clarabel stops short of the optimum on a handful


def test_projection_reduces_to_the_plain_cone_and_ball():
    rng = np.random.default_rng(6)
    for _ in range(200):
        mu, c, _, _, _, n = _random_contact(rng)
        z = rng.normal(size=3)
        f, s, _ = kern.model_projection(mu, c, 0.0, math.inf, 0.0, n, z, 0.0)
        h = kern.cone_projection(mu, *n, *(z - c * n))
        np.testing.assert_allclose(f, np.array(h[:3]) + c * n, atol=1e-14)
        assert s == 0.0
        fb, _ = kern.ball_projection(0.7, z)
        np.testing.assert_allclose(fb, z * min(1.0, 0.7 / np.linalg.norm(z)), rtol=1e-14)


def test_projection_jacobian_matches_finite_differences():
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(1500):
        mu, c, lo, hi, gamma, n = _random_contact(rng)
        x0 = np.r_[rng.normal(size=3) * 2, rng.normal() * 2]
        _, _, J = kern.model_projection(mu, c, lo, hi, gamma, n, x0[:3], x0[3])
        k = 4 if gamma > 0 else 3
        Jfd = np.zeros((4, 4))
        h = 1e-7
        for j in range(k):
            e = np.zeros(4)
            e[j] = h
            fp, sp_, Jp = kern.model_projection(
                mu, c, lo, hi, gamma, n, x0[:3] + e[:3], x0[3] + e[3]
            )
            fm, sm, Jm = kern.model_projection(
                mu, c, lo, hi, gamma, n, x0[:3] - e[:3], x0[3] - e[3]
            )
            if not np.array_equal(Jp != 0, Jm != 0):
                break  # a kink within h: no derivative to compare
            Jfd[:, j] = (np.r_[fp, sp_] - np.r_[fm, sm]) / (2 * h)
        else:
            np.testing.assert_allclose(J[:k, :k], Jfd[:k, :k], atol=1e-6)
            np.testing.assert_allclose(J, J.T, atol=1e-15)
            assert np.linalg.eigvalsh(J).min() >= -1e-12  # a projection's: PSD, <= I
            assert np.linalg.eigvalsh(J).max() <= 1 + 1e-12
            checked += 1
        for zb in (rng.normal(size=3) * 3,):
            fb, Jb = kern.ball_projection(1.3, zb)
            Jbfd = np.column_stack(
                [
                    (
                        kern.ball_projection(1.3, zb + h * e)[0]
                        - kern.ball_projection(1.3, zb - h * e)[0]
                    )
                    / (2 * h)
                    for e in np.eye(3)
                ]
            )
            np.testing.assert_allclose(Jb, Jbfd, atol=1e-6)
    assert checked > 1000


def test_dual_hessian_with_torsion_columns_matches_finite_differences():
    """H = sum_i w_i G_i J_i G_i^T (G_i with the torsion column) is the derivative of
    -grad g = W F(l) + sum_i gamma_i s_i(l) n_i - Q, in the grasp's frame."""
    rng = np.random.default_rng(8)
    for trial in range(6):
        g = random_model_grasp(rng, 5)
        model = exact.kernel_inputs(g).model
        S = np.zeros((layout.WORK_ROWS, 6))
        S[layout.R_BS, 0] = 1.0
        F = np.zeros((5, 3))
        T = np.zeros(5)
        S[layout.R_QR] = rng.uniform(-1, 1, 6)
        for _ in range(4):
            l0 = rng.normal(size=6)
            S[layout.R_L] = l0
            kern._evaluate(
                model, 0.1 * trial, S, layout.R_QR, layout.R_L, F, T, layout.R_G1, layout.R_H1, True
            )
            H = np.tril(S[layout.R_H1 : layout.R_H1 + 6])
            H = H + np.tril(H, -1).T
            g0 = S[layout.R_G1].copy()
            Jfd = np.zeros((6, 6))
            for k in range(6):
                S[layout.R_L] = l0
                S[layout.R_L, k] += 1e-7
                kern._evaluate(
                    model,
                    0.1 * trial,
                    S,
                    layout.R_QR,
                    layout.R_L,
                    F,
                    T,
                    layout.R_G2,
                    layout.R_H2,
                    True,
                )
                Jfd[:, k] = -(S[layout.R_G2] - g0) / 1e-7
            np.testing.assert_allclose(Jfd, H, atol=2e-5)


# ----------------------------------------------------------------------------------
# Each constraint
# ----------------------------------------------------------------------------------
def test_minimum_grip_holds_the_object_at_zero_wrench():
    g = Grasp(**TWO, friction=0.5, min_normal_force=2.0)
    r = solve(g, np.zeros(6), method="optimal")
    assert r.converged and r.method == "optimal", r.message
    np.testing.assert_allclose(r.forces, [[-2.0, 0, 0], [2.0, 0, 0]], atol=1e-12)
    # and with a load: each normal force stays >= 2 N
    Q = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    r = solve(g, Q, method="optimal")
    assert r.converged
    assert np.all(np.einsum("ij,ij->i", r.forces, g.normals) >= 2.0 - 1e-12)
    np.testing.assert_allclose(_wrench(g, r), Q, atol=1e-12)
    # without the grip the zero wrench drops the object (zero forces)
    assert not np.any(solve(Grasp(**TWO, friction=0.5), np.zeros(6), method="optimal").forces)


def test_ceilings_are_respected_and_shift_the_load():
    """Without ceilings the pull-up of a 4-contact grasp loads the contacts unevenly;
    with a ceiling the answer moves load to the other contacts, exactly on the limit."""
    Q = np.array([0.0, 0.0, 1.0, 0.3, 0.0, 0.0])
    free = solve(Grasp(**FOUR, friction=0.5), Q, method="optimal")
    fn_free = np.einsum("ij,ij->i", free.forces, np.array(FOUR["normals"]))
    low = Grasp(**FOUR, friction=0.5, max_normal_force=0.8 * fn_free.max())
    assert_certified_infeasible(low, Q, solve(low, Q, method="optimal"))  # too low
    cap = 0.97 * fn_free.max()
    g = Grasp(**FOUR, friction=0.5, max_normal_force=cap)
    r = solve(g, Q, method="optimal")
    assert r.converged, r.message
    fn = np.einsum("ij,ij->i", r.forces, g.normals)
    assert fn.max() <= cap * (1 + 1e-12) and np.isclose(fn.max(), cap, rtol=1e-9)
    assert_admissible(g, r)
    status, Fr, taur = reference_min_norm(g, Q)
    assert status in ("Solved", "AlmostSolved")
    assert_agrees(r.forces, r.torques, Fr, 0 * r.torques)


def test_soft_fingers_hold_a_moment_about_the_contact_axis():
    """Two point contacts on a line cannot resist a moment about it (the wrench is
    outside range W: certified infeasible); soft fingers can, with |tau| <= gamma f_n."""
    Q = np.array([0.0, 0.0, 0.0, 0.05, 0.0, 0.0])
    point = Grasp(**TWO, friction=0.5, min_normal_force=1.0)
    rp = solve(point, Q, method="optimal")
    assert_certified_infeasible(point, Q, rp)
    g = Grasp(**TWO, friction=0.5, min_normal_force=1.0, torsional_friction=0.02)
    r = solve(g, Q, method="optimal")
    assert r.converged and r.method == "optimal", r.message
    np.testing.assert_allclose(r.torques, [-0.025, 0.025], rtol=1e-9)  # shared equally
    np.testing.assert_allclose(_wrench(g, r), Q, atol=1e-12)
    fn = np.einsum("ij,ij->i", r.forces, g.normals)
    assert np.all(np.abs(r.torques) <= 0.02 * fn + 1e-12)
    # a moment beyond what the minimum grip holds squeezes harder: f_n = |tau| / gamma
    r = solve(g, 4 * Q, method="optimal")
    assert r.converged
    fn = np.einsum("ij,ij->i", r.forces, g.normals)
    np.testing.assert_allclose(fn, [5.0, 5.0], rtol=1e-9)
    np.testing.assert_allclose(r.torques, [-0.1, 0.1], rtol=1e-9)
    assert certify(g, 4 * Q, r.forces, r.torques)[0]


def test_bidirectional_ceiling_bounds_the_force_magnitude():
    bidir = [True, False, False, False]
    g = Grasp(**FOUR, friction=0.5, bidirectional=bidir, max_normal_force=[0.2, 5.0, 5.0, 5.0])
    Q = np.array([0.9, 0.0, 0.1, 0.0, 0.0, 0.05])
    free = solve(Grasp(**FOUR, friction=0.5, bidirectional=bidir), Q, method="optimal")
    assert np.linalg.norm(free.forces[0]) > 0.25  # without the ceiling it pulls harder
    r = solve(g, Q, method="optimal")
    assert r.converged, r.message
    assert np.linalg.norm(r.forces[0]) <= 0.2 * (1 + 1e-12)
    assert np.isclose(np.linalg.norm(r.forces[0]), 0.2, rtol=1e-9)  # the ceiling binds
    assert r.friction_margin[0] == pytest.approx(0.2 - np.linalg.norm(r.forces[0]), abs=1e-12)
    status, Fr, _ = reference_min_norm(g, Q)
    assert status in ("Solved", "AlmostSolved")
    assert_agrees(r.forces, r.torques, Fr, 0 * r.torques)


def test_cone_shift_above_a_ceiling_is_refused():
    g = Grasp(**FOUR, friction=0.5, max_normal_force=[1.0, 5.0, 5.0, 5.0])
    with pytest.raises(FLRSInputError, match="cone_shift"):
        solve(g, np.ones(6) * 0.1, method="optimal", cone_shift=2.0)
    with pytest.raises(FLRSInputError, match="cone_shift"):
        exact.solve_optimal_batch(g, np.ones((2, 6)) * 0.1, cone_shift=2.0)


# ----------------------------------------------------------------------------------
# Infeasible instances: certificates against the support function
# ----------------------------------------------------------------------------------
def test_unbalanced_minimum_grip_at_zero_wrench_is_certified_infeasible():
    """Three contacts pressing from one side with a minimum grip cannot balance."""
    P = [[0.3, 0.0, 1.0], [-0.3, 0.2, 1.0], [0.0, -0.3, 1.0]]
    N = [[0.0, 0.0, -1.0]] * 3
    g = Grasp(P, N, friction=0.5, min_normal_force=0.5)
    for Q in (np.zeros(6), np.array([0.0, 0.0, 0.1, 0, 0, 0])):
        r = solve(g, Q, method="optimal")
        assert r.method == "optimal" and r.fallbacks == 0
        assert_certified_infeasible(g, Q, r)
        assert reference_min_norm(g, Q)[0] == "PrimalInfeasible"
    # the same grasp holds a load that the grip can push against
    assert solve(g, np.array([0.0, 0.0, -2.0, 0, 0, 0]), method="optimal").converged


def test_a_wrench_too_large_for_the_ceilings_is_certified_infeasible():
    g = Grasp(**FOUR, friction=0.5, max_normal_force=2.0, torsional_friction=0.01)
    small = np.array([0.3, 0.2, 0.4, 0.0, 0.0, 0.02])
    assert solve(g, small, method="optimal").converged
    big = 10 * small
    r = solve(g, big, method="optimal")
    assert r.fallbacks == 0
    assert_certified_infeasible(g, big, r)
    assert np.isfinite(support(g, r.certificate))  # bounded by the ceilings: exact
    assert reference_min_norm(g, big)[0] == "PrimalInfeasible"
    assert exact.certificate_quality(g, big, r.certificate)[0]
    assert not exact.certificate_quality(g, small, r.certificate)[0]


def test_the_support_function_matches_clarabel():
    """The closed form used above against an LP/SOCP: maximize d.(W F + T tau)."""
    import clarabel
    import scipy.sparse as sp

    rng = np.random.default_rng(9)
    g = Grasp(
        **FOUR,
        friction=0.6,
        min_normal_force=0.3,
        max_normal_force=[2.0, 3.0, 1.0, 4.0],
        torsional_friction=[0.05, 0.0, 0.02, 0.1],
    )
    for _ in range(10):
        d = rng.normal(size=6)
        # max d.Q over Q = W F + T tau: maximize via the reference data (a zero wrench
        # row set is replaced by the objective)
        m = g.m
        nv = 4 * m
        Aeq = np.zeros((6, nv))
        for i in range(m):
            for k in range(3):
                e = np.zeros(3)
                e[k] = 1.0
                Aeq[k, 4 * i + k] = 1.0
                Aeq[3:, 4 * i + k] = np.cross(g.positions[i], e)
            Aeq[3:, 4 * i + 3] = g.torsional_friction[i] * g.normals[i]
        rows, b, socs = [], [], []
        for i in range(m):
            n = g.normals[i]
            for fc, sc, bb in (
                (-1, 0, -0.3),
                (1, 0, g.max_normal_force[i]),
                (-1, 1, 0),
                (-1, -1, 0),
            ):
                r = np.zeros(nv)
                r[4 * i : 4 * i + 3] = fc * n
                r[4 * i + 3] = sc
                rows.append(r)
                b.append(bb)
            t1, t2 = _tangents(n)
            blk = np.zeros((3, nv))
            blk[0, 4 * i : 4 * i + 3] = -0.6 * n
            blk[1, 4 * i : 4 * i + 3] = -t1
            blk[2, 4 * i : 4 * i + 3] = -t2
            socs.append(blk)
        A = sp.csc_matrix(np.vstack([np.array(rows)] + socs))
        bb = np.concatenate([b, np.zeros(3 * m)])
        cones = [clarabel.NonnegativeConeT(len(rows))] + [clarabel.SecondOrderConeT(3)] * m
        sol = clarabel.DefaultSolver(
            sp.csc_matrix((nv, nv)), -(Aeq.T @ d), A, bb, cones, _clarabel_settings()
        ).solve()
        assert support(g, d) == pytest.approx(-sol.obj_val, rel=1e-7)


# ----------------------------------------------------------------------------------
# Agreement with the independent formulation; options; batches
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("m", [2, 3, 4, 6, 8, 10])
def test_random_model_grasps_agree_with_the_reference(m):
    rng = np.random.default_rng([10, m])
    feasible = infeasible = 0
    for _ in range(12):
        g = random_model_grasp(rng, m)
        Q = rng.uniform(-1, 1, 6) * 0.5
        r = solve(g, Q, method="optimal")
        status, Fr, taur = reference_min_norm(g, Q)
        if status in ("Solved", "AlmostSolved"):
            feasible += 1
            assert r.converged, r.message
            assert r.fallbacks == 0 and r.method == "optimal"
            assert_agrees(r.forces, r.torques, Fr, taur)
            x = np.r_[r.forces.ravel(), r.torques]
            assert_admissible(g, r)
            assert np.linalg.norm(_wrench(g, r) - Q) <= 1e-9 * max(np.linalg.norm(x), 1)
            assert certify(g, Q, r.forces, r.torques)[0]
        else:  # (Almost)PrimalInfeasible, or Clarabel stalled: the kernel must prove it
            assert "Infeasible" in status or not r.converged, status
            infeasible += 1
            assert_certified_infeasible(g, Q, r)
    assert feasible >= (3 if m > 2 else 0) and feasible + infeasible == 12


def test_weights_cone_shift_and_warm_start_with_the_model():
    rng = np.random.default_rng(11)
    g = Grasp(
        **FOUR,
        friction=0.7,
        min_normal_force=[0.2, 0.0, 0.3, 0.0],
        max_normal_force=[3.0, np.inf, 2.5, 4.0],
        torsional_friction=[0.03, 0.0, 0.05, 0.02],
    )
    w = np.array([1.0, 2.0, 0.5, 3.0])
    Q = np.array([0.2, -0.3, 0.4, 0.05, -0.02, 0.03])
    for shift, weights in ((0.0, None), (0.05, None), (0.0, w), (0.1, w)):
        r = solve(g, Q, method="optimal", cone_shift=shift, weights=weights)
        assert r.converged and r.method == "optimal", r.message
        status, Fr, taur = reference_min_norm(g, Q, shift, weights)
        assert status in ("Solved", "AlmostSolved")
        assert_agrees(r.forces, r.torques, Fr, taur)
        assert_admissible(g, r, shift)
    # warm start: a slowly moving wrench, each solve from the last one's dual
    prev = solve(g, Q, method="optimal")
    cold_its = []
    warm_its = []
    for k in range(20):
        Qk = Q + 0.01 * k * rng.normal(size=6) * 0.1
        cold = solve(g, Qk, method="optimal")
        warm = solve(g, Qk, method="optimal", warm_start=prev)
        assert warm.converged and cold.converged
        np.testing.assert_allclose(warm.forces, cold.forces, atol=1e-9)
        np.testing.assert_allclose(warm.torques, cold.torques, atol=1e-10)
        cold_its.append(cold.iterations)
        warm_its.append(warm.iterations)
        prev = warm
    assert np.mean(warm_its) < np.mean(cold_its)


def test_batch_rows_equal_single_solves_with_the_model():
    rng = np.random.default_rng(12)
    g = random_model_grasp(rng, 5)
    Qs = rng.uniform(-1, 1, (12, 6)) * 0.5
    Qs[3] = 30 * Qs[3]  # likely beyond the ceilings
    for method in ("optimal", "auto"):
        b = solve_batch(g, Qs, method=method)
        assert b.requested_method == method
        for j in range(len(Qs)):
            r = solve(g, Qs[j], method=method)
            np.testing.assert_array_equal(b.forces[j], r.forces)
            np.testing.assert_array_equal(b.torques[j], r.torques)
            np.testing.assert_array_equal(b.friction_margin[j], r.friction_margin)
            assert b.status[j] == r.status.value and b.messages[j] == r.message
            if r.certificate is not None:
                np.testing.assert_array_equal(b.certificates[j], r.certificate)
    assert "FLRS skipped" in solve(g, Qs[0], method="auto").message


def test_kernel_margins_and_residual_are_certifys():
    """The kernel's final check reports what certify measures (margins over every slack,
    the residual with the torsion moments)."""
    rng = np.random.default_rng(13)
    for _ in range(20):
        g = random_model_grasp(rng, 6)
        Q = rng.uniform(-1, 1, 6) * 0.3
        r = solve(g, Q, method="optimal")
        if not r.converged:
            continue
        valid, res, marg, _ = certify(g, Q, r.forces, r.torques)
        assert valid
        np.testing.assert_allclose(r.friction_margin, marg, atol=1e-12)
        assert r.residual == pytest.approx(res, abs=1e-12)
        np.testing.assert_allclose(
            r.friction_margin, flrs_core.friction_margin(g, r.forces, r.torques), atol=1e-12
        )


def test_grasps_without_the_model_are_solved_as_before():
    """The default fields give the plain kernel path: same answers bit for bit as a grasp
    built without them, no torques stored."""
    rng = np.random.default_rng(14)
    for _ in range(10):
        P = rng.normal(size=(5, 3))
        N = -P + 0.3 * rng.normal(size=(5, 3))
        a = Grasp(P, N, 0.6)
        b = Grasp(P, N, 0.6, min_normal_force=0.0, max_normal_force=np.inf, torsional_friction=0)
        Q = rng.uniform(-1, 1, 6)
        ra, rb = solve(a, Q, method="optimal"), solve(b, Q, method="optimal")
        np.testing.assert_array_equal(ra.forces, rb.forces)
        assert ra.tau is None and rb.tau is None
        assert not exact.kernel_inputs(a).uses_model

"""The per-grasp tables' LAPACK-free paths (flrs_core._grasp_kernel): the Cholesky proof of
an eigenvalue floor, the rank-6 test built on it, and the cold start's inverse M0.

docs/design.md, "Per-grasp tables without LAPACK", gives the proof these tests probe.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from flrs_core import Grasp, exact
from flrs_core import _grasp_kernel as tables
from flrs_core import _model_layout as layout

EPS = np.finfo(float).eps


def _spd(rng, ratio, scale=1.0):
    """A symmetric 6 x 6 matrix with lambda_min / lambda_max = ratio (exactly, before
    rounding), eigenvalues spread log-uniformly in between."""
    V, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    lam = np.sort(np.exp(rng.uniform(np.log(ratio), 0.0, size=6)))
    lam[0], lam[-1] = ratio, 1.0
    G = (V * (scale * lam)) @ V.T
    return 0.5 * (G + G.T)


@pytest.mark.parametrize("ratio", [1e-8, 1e-4])
def test_eigenvalue_floor_is_never_claimed_below_it(ratio):
    """Matrices whose eigenvalue ratio is just below the floor (by 1e-3 down to a factor
    100) are never proved; ratios a factor 3 above it always are (||G||_F <= sqrt(6)
    lambda_max is the proof's only slack besides rounding)."""
    rng = np.random.default_rng(11)
    L = np.empty((6, 6))
    for trial in range(400):
        scale = 10.0 ** rng.uniform(-6, 6)
        below = ratio * (1.0 - 10.0 ** rng.uniform(-3, -0.01))
        G = _spd(rng, below, scale)
        lam = np.linalg.eigvalsh(G)
        if lam[0] >= ratio * lam[-1]:  # (rounding of the construction moved it above)
            continue
        assert not tables._eigenvalue_floor_proved(G, ratio, 4, L), (trial, lam)
        above = _spd(rng, 3.0 * ratio, scale)
        assert tables._eigenvalue_floor_proved(above, ratio, 4, L), trial


def test_eigenvalue_floor_refuses_what_is_not_a_gram_matrix():
    L = np.empty((6, 6))
    G = np.eye(6)
    for bad in (np.nan, np.inf, -1.0, 0.0):
        H = G.copy()
        H[2, 2] = bad
        assert not tables._eigenvalue_floor_proved(H, 1e-8, 4, L), bad
    assert not tables._eigenvalue_floor_proved(np.zeros((6, 6)), 1e-8, 4, L)
    assert not tables._eigenvalue_floor_proved(np.full((6, 6), 1e300), 1e-8, 4, L)


def _old_full_rank(geo):
    """The previous test: eigenvalues of the unit-weight Gram matrix (numpy's eigvalsh)."""
    lam = np.linalg.eigvalsh(tables._weighted_gram(geo, np.ones(geo.shape[0])))
    return lam[0] > tables.GRAM_FULL_RANK * lam[5]


def _geo(grasp):
    fr = grasp.frame
    geo = np.zeros((grasp.m, layout.GEO_COLUMNS))
    geo[:, 0:3] = (grasp.positions - fr.center) / fr.length
    geo[:, 3:6] = grasp.normals
    geo[:, 7] = np.where(grasp.engagement == 0, layout.CONTACT_OFF, layout.CONTACT_CONE)
    return geo


def _grasps(rng, count):
    """Random grasps (m = 2..10, some disengaged contacts), nearly collinear ones
    (deviation 1e-13 .. 1e-1 of the length) and nearly coplanar ones."""
    out = []
    for trial in range(count):
        m = int(rng.integers(2, 11))
        kind = trial % 3
        if kind == 0:
            P = rng.normal(size=(m, 3))
        elif kind == 1:
            d = rng.normal(size=3)
            P = np.outer(rng.normal(size=m), d) + rng.normal(size=3)
            P += rng.normal(size=(m, 3)) * 10.0 ** rng.uniform(-13, -1)
        else:
            P = rng.normal(size=(m, 3))
            P[:, 2] = 10.0 ** rng.uniform(-13, -1) * rng.normal(size=m)
        s = np.where(rng.random(m) < 0.15, 0.0, rng.uniform(0.05, 1.0, size=m))
        if not s.any():
            s[0] = 1.0
        try:
            g = Grasp(P, rng.normal(size=(m, 3)), rng.uniform(0.2, 1.0, size=m), engagement=s)
        except Exception:  # noqa: BLE001 (a drawn grasp Grasp refuses: coincident contacts)
            continue
        out.append(g)
    return out


def test_rank_test_decides_as_the_eigenvalue_test_did():
    """_full_rank_by_gram (Cholesky proof, eigvalsh where it proves nothing) against the
    eigvalsh test alone, on random, nearly collinear and nearly coplanar grasps."""
    rng = np.random.default_rng(5)
    decided = 0
    for g in _grasps(rng, 600):
        geo = _geo(g)
        new = tables._full_rank_by_gram(geo)
        assert new == _old_full_rank(geo), g
        decided += new
    assert decided > 150


def _old_m0(H0):
    """M0 as _pack_model computed it before: the pseudo-inverse from eigh, eigenvalues
    under 1e-12 of the largest dropped."""
    lam, V = np.linalg.eigh(H0)
    keep = np.abs(lam) > 1e-12 * np.abs(lam).max()
    return (V[:, keep] / lam[keep]) @ V[:, keep].T


def _exact_inverse(H):
    """The inverse of the float matrix H (6, 6) in exact rational arithmetic, rounded."""
    n = H.shape[0]
    A = [
        [Fraction(float(x)) for x in row] + [Fraction(int(i == j)) for j in range(n)]
        for i, row in enumerate(H)
    ]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(A[r][c]))
        A[c], A[p] = A[p], A[c]
        A[c] = [x / A[c][c] for x in A[c]]
        for r in range(n):
            if r != c and A[r][c] != 0:
                f = A[r][c]
                A[r] = [x - f * y for x, y in zip(A[r], A[c])]
    return np.array([[float(x) for x in row[n:]] for row in A])


def test_cold_start_inverse_matches_the_eigen_decomposition():
    """M0 from the Cholesky factor against the eigh-based pseudo-inverse it replaces and
    against the exact inverse, on the default weights of random and near-degenerate
    grasps.  Where the factor is used (cond(H0) <= 1e4 proved) it is within 1e-12 of
    the exact inverse (relative, Frobenius), and as close as eigh's or closer; the old
    and new M0 differ by their rounding (cond eps), within 1e-12 up to cond 1e3.  The
    rest keep the eigh path."""
    rng = np.random.default_rng(9)
    by_factor = by_eigh = 0
    L = np.empty((6, 6))
    for g in _grasps(rng, 600):
        geo = _geo(g)
        geo[:, 8] = g.engagement
        winv = tables.inverse_weights(g.engagement, np.ones(g.m), geo[:, 7])
        H0 = tables._weighted_gram(geo, winv)
        M = np.zeros((6, 6))
        tables._cold_start_inverse(H0, g.m, M)
        old = _old_m0(H0)
        np.testing.assert_array_equal(M, M.T)
        cond = np.linalg.cond(H0)
        if tables._eigenvalue_floor_proved(H0, tables.M0_DIRECT, g.m, L):
            by_factor += 1
            diff = np.linalg.norm(M - old) / np.linalg.norm(old)
            assert diff <= 4.0 * cond * EPS and (cond > 1e3 or diff <= 1e-12), (diff, cond)
            if by_factor <= 120:
                ex = _exact_inverse(H0)
                err = np.linalg.norm(M - ex) / np.linalg.norm(ex)
                err_old = np.linalg.norm(old - ex) / np.linalg.norm(ex)
                assert err <= 1e-12 and err <= 2.0 * err_old + 4 * EPS, (err, err_old, cond)
        else:
            by_eigh += 1
            if cond < 1e8:  # (numpy's eigh and numba's differ by cond * eps)
                np.testing.assert_allclose(M, old, rtol=0, atol=100 * cond * EPS * abs(old).max())
    assert by_factor > 200 and by_eigh > 100, (by_factor, by_eigh)


def test_packed_model_carries_the_cold_start_inverse():
    """The packed model's M0 block is _cold_start_inverse of H0 = W D^-1 W^T (the model's
    own geometry table and inverse weights)."""
    rng = np.random.default_rng(2)
    for g in _grasps(rng, 60):
        data = exact.kernel_inputs(g)
        model = np.asarray(data.model)
        m = g.m
        geo = model[layout.O_GEO : layout.O_GEO + layout.GEO_COLUMNS * m].reshape(m, -1)
        winv = model[
            layout.O_GEO + layout.GEO_COLUMNS * m : layout.O_GEO + (layout.GEO_COLUMNS + 1) * m
        ]
        M = np.zeros((6, 6))
        tables._cold_start_inverse(tables._weighted_gram(geo, winv), m, M)
        np.testing.assert_array_equal(model[layout.O_M0 : layout.O_M0 + 36].reshape(6, 6), M)


def test_unit_weights_share_one_gram_matrix_and_one_proof():
    """model_tables builds H0 = W D^-1 W^T once and, where every engaged contact's weight
    is 1, proves M0's eigenvalue floor on it as the rank test's G (docs/design.md, "One
    Gram matrix where the weights are unit").  On unit and partial engagements, soft
    contacts among them: the packed M0 is the old _cold_start_inverse of the model's own
    H0, bit for bit; with unit weights H0 is G bit for bit, and wherever M0's proof holds
    the rank test alone says rank 6 too (and the solver takes W_e as full rank)."""
    rng = np.random.default_rng(17)
    L = np.empty((6, 6))
    proved = unit_count = 0
    for trial, g in enumerate(_grasps(rng, 600)):
        on = g.engagement > 0
        if trial % 2 and on.sum() >= 2:  # the same contacts, fully engaged
            g = Grasp(g.positions[on], g.normals[on], g.friction[on])
        if trial % 3 == 0:  # soft fingers: the torsion column enters the Gram matrix
            g = Grasp(
                g.positions,
                g.normals,
                g.friction,
                engagement=g.engagement,
                torsional_friction=rng.uniform(0.0, 0.02, size=g.m),
            )
        data = exact.kernel_inputs(g)
        model, m = np.asarray(data.model), g.m
        geo = model[layout.O_GEO : layout.O_GEO + layout.GEO_COLUMNS * m].reshape(m, -1)
        winv = model[
            layout.O_GEO + layout.GEO_COLUMNS * m : layout.O_GEO + (layout.GEO_COLUMNS + 1) * m
        ]
        H0 = tables._weighted_gram(geo, winv)
        M = np.zeros((6, 6))
        tables._cold_start_inverse(H0, m, M)
        np.testing.assert_array_equal(model[layout.O_M0 : layout.O_M0 + 36].reshape(6, 6), M)
        engaged = geo[:, 7] != layout.CONTACT_OFF
        if not (engaged.any() and np.all(winv[engaged] == 1.0)):
            continue
        unit_count += 1
        G = tables._weighted_gram(geo, np.ones(m))
        np.testing.assert_array_equal(G, H0)
        if tables._eigenvalue_floor_proved(G, tables.M0_DIRECT, m, L):
            proved += 1
            assert tables._full_rank_by_gram(geo), g
            assert not data.rank_deficient, g
    assert unit_count > 250 and proved > 150, (unit_count, proved)


def test_grasp_buffer_fills_the_callers_array_and_refuses_one_of_another_length():
    """``grasp_buffer`` writes the grasp's numbers into the array it is given (the layout
    ``BUF_*``: positions, unit normals, friction, engagement) and refuses, writing
    nothing, an array of another length than 8 m."""
    rng = np.random.default_rng(5)
    m = 4
    P = rng.normal(size=(m, 3))
    N = -P * rng.uniform(0.5, 2.0, size=(m, 1))  # (not unit: the buffer holds unit normals)
    buf = np.full(tables.BUF_LEN * m, np.nan)
    ok, scale = tables.grasp_buffer()(P, N, np.empty(0), 0.6, np.empty(0), buf)
    assert ok and scale == Grasp(P, N, 0.6).scale
    np.testing.assert_array_equal(buf, Grasp(P, N, 0.6)._buf)
    np.testing.assert_allclose(np.linalg.norm(buf[3 * m : 6 * m].reshape(m, 3), axis=1), 1.0)
    for length in (tables.BUF_LEN * m - 1, tables.BUF_LEN * m + 1, 0):
        short = np.full(length, 7.0)
        ok, _ = tables.grasp_buffer()(P, N, np.empty(0), 0.6, np.empty(0), short)
        assert not ok and np.all(short == 7.0), length

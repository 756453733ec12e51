"""The compiled per-grasp set-up of FLRS (``_flrs_kernel.flrs_tables``) against the
numpy definitions it replaces (issue #15).

Bit for bit: the grasp's frame (positions, centre, length, size), normals, contact
frames (``cf_ini.m``), friction, engagement, flags, bounds, the pair directions e_ij
(``gf_ini.m``) and the range projector (the exact solver's).  To 1e-12 only: the start
map ``M = S (W''_s)#`` (eq. A.1), which the kernel takes from a Cholesky factor of the
weighted Gram matrix where its condition is proved small, else from numba's SVD (numpy's
reference uses numpy's SVD); and therefore the forces FLRS reaches from it, compared here
on random grasps.  The two ways of the start map against each other (1e-13 relative), on
random and near-degenerate grasps: the tests at the end.
"""

from __future__ import annotations

import numpy as np
import pytest

from flrs_core import SEED_GRASPS, Grasp, exact, solve
from flrs_core import _flrs_driver as D
from flrs_core import _flrs_kernel as K
from flrs_core import flrs as F
from flrs_core.grasp import sphere_positions


def _numpy_tables(g: Grasp):
    """geo and rng as the driver built them before the compiled set-up (numpy)."""
    m = g.m
    fr = g.frame
    geo = np.empty((m, K.GEO_E + 3 * m))
    geo[:, K.GEO_POS : K.GEO_POS + 3] = fr.positions
    geo[:, K.GEO_NORMAL : K.GEO_NORMAL + 3] = g.normals
    geo[:, K.GEO_FRAME : K.GEO_FRAME + 9] = g.frames.reshape(m, 9)
    geo[:, K.GEO_MU] = g.friction
    geo[:, K.GEO_S] = g.engagement
    geo[:, K.GEO_BIDIR] = g.bidirectional
    geo[:, K.GEO_START : K.GEO_START + 18] = F.transitional_start_map(g).reshape(m, 18)
    geo[:, K.GEO_LO], geo[:, K.GEO_HI] = F.normal_bounds(g)
    geo[:, K.GEO_E :] = g.internal_directions.reshape(m, 3 * m)
    rng = np.zeros(K.RG_SIZE)
    rng[K.RG_CENTER : K.RG_CENTER + 3] = fr.center
    rng[K.RG_L] = fr.length
    rng[K.RG_LINV] = 1.0 / fr.length
    rng[K.RG_MSCALE] = fr.length / fr.size
    pnull = exact.kernel_inputs(g).pnull
    rng[K.RG_K] = 1.0 if np.any(pnull) else 0.0
    rng[K.RG_PNULL : K.RG_PNULL + 36] = pnull.reshape(36)
    return geo, rng


def _random_grasp(rng: np.random.Generator, m: int) -> Grasp:
    """A random sphere grasp, sometimes far from the origin, with engagement, flags and
    bounds of every kind, or fewer directions than 6 (m <= 2, collinear contacts)."""
    kind = rng.integers(6)
    if kind == 0 and m >= 3:  # collinear: rank-deficient W_e, the SVD branch
        t = np.sort(rng.uniform(-1, 1, m))
        P = np.stack([t, 0.1 * t, np.zeros(m)], axis=1)
        N = rng.normal(size=(m, 3))
    else:
        P = sphere_positions(rng.uniform(-180, 180, m), rng.uniform(-80, 80, m))
        P = P * rng.uniform(0.01, 3.0) + rng.normal(size=3) * 10.0 ** rng.integers(-2, 5)
        N = -(P - P.mean(axis=0)) + 0.3 * rng.normal(size=(m, 3))
    kw: dict = {}
    if kind == 1:
        kw["engagement"] = np.where(rng.uniform(size=m) < 0.3, 0.0, rng.uniform(0.01, 1.0, m))
    if kind == 2:
        kw["engagement"] = 10.0 ** rng.uniform(-6, 0, m)
    if kind == 3:
        kw["bidirectional"] = rng.uniform(size=m) < 0.4
    if kind == 4:
        kw["min_normal_force"] = rng.uniform(0.0, 0.2, m)
        kw["max_normal_force"] = np.where(rng.uniform(size=m) < 0.5, np.inf, 3.0)
    if kind == 5 and m >= 4:
        kw["engagement"] = np.r_[0.0, np.ones(m - 1)]
    return Grasp(P, N, rng.uniform(0.1, 1.2, m), **kw)


def _grasps(seed: int, count: int):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        m = int(rng.integers(1, 13))
        try:
            out.append(_random_grasp(rng, m))
        except Exception:  # noqa: BLE001 - a random draw Grasp refuses (coincident points)
            continue
    return out


def _start_cols():
    return slice(K.GEO_START, K.GEO_START + 18)


@pytest.mark.parametrize("seed", range(4))
def test_compiled_tables_equal_the_numpy_definitions(seed):
    """Every entry bit for bit but the start map; that to 1e-12 of its largest entry."""
    seen_rank_deficient = seen_disengaged = 0
    for g in _grasps(seed, 150):
        geo, rng = D.prepared(g).geo, D.prepared(g).rng
        ref_geo, ref_rng = _numpy_tables(g)
        start = _start_cols()
        not_start = np.ones(geo.shape[1], dtype=bool)
        not_start[start] = False
        np.testing.assert_array_equal(geo[:, not_start], ref_geo[:, not_start])
        np.testing.assert_array_equal(rng, ref_rng)
        M, ref_M = geo[:, start], ref_geo[:, start]
        scale = max(1.0, float(np.max(np.abs(ref_M))))
        np.testing.assert_allclose(M, ref_M, rtol=0, atol=1e-12 * scale)
        off = np.asarray(g.engagement) == 0.0
        assert not M[off].any()  # a disengaged contact's rows exactly zero, as before
        seen_rank_deficient += rng[K.RG_K] != 0.0
        seen_disengaged += bool(off.any())
    assert seen_rank_deficient >= 10 and seen_disengaged >= 5  # both branches covered


#: Forces of runs that stop at the iteration limit, relative to their size.  There the
#: iteration does not contract: the start map's 1e-15 difference (Cholesky against
#: numpy's SVD) grew to at most 4e-10 in 30 steps on these 360 pairs.  A wrong table
#: entry moves the forces by O(1).
LIMIT_RUN_RTOL = 1e-8


@pytest.mark.parametrize("seed", range(3))
def test_forces_from_the_compiled_set_up_equal_the_numpy_set_up(seed):
    """FLRS from the compiled tables against FLRS from the numpy ones (the same kernel):
    the same status and iterations; forces to 1e-12 relative to their size where FLRS
    converges, to LIMIT_RUN_RTOL where it stops at the iteration limit."""
    wr = np.random.default_rng(100 + seed)
    iterations = converged = 0
    for g in _grasps(10 + seed, 120):
        Q = wr.uniform(-1, 1, 6)
        prep = D.prepared(g)
        p = D.DEFAULT_PARAMS
        ref_geo, ref_rng = _numpy_tables(g)
        F1, m1, i1 = K.flrs_solve(Q, prep.geo, prep.rng, p.fpar, p.ipar, *prep.dummies)
        F2, m2, i2 = K.flrs_solve(Q, ref_geo, ref_rng, p.fpar, p.ipar, *prep.dummies)
        assert i1[0] == i2[0] and i1[1] == i2[1], (g, Q)
        scale = max(1.0, float(np.max(np.abs(F2))))
        rtol = LIMIT_RUN_RTOL if i1[0] == K.MAX_ITERATIONS else 1e-12
        np.testing.assert_allclose(F1, F2, rtol=0, atol=rtol * scale)
        iterations += int(i1[1])
        converged += i1[0] == K.CONVERGED
    assert iterations > 200 and converged >= 30  # real iterations, both kinds of run


def test_public_solve_on_a_new_grasp_uses_the_compiled_set_up(monkeypatch):
    """solve(Grasp(...), Q) builds its FLRS inputs by flrs_tables alone: no numpy start
    map, no exact-solver tables."""
    calls = []
    monkeypatch.setattr(F, "transitional_start_map", lambda *a, **k: calls.append("start"))
    monkeypatch.setattr(exact, "kernel_inputs", lambda *a, **k: calls.append("exact"))
    seed = SEED_GRASPS[4]
    g = Grasp(seed.positions, seed.normals, seed.friction)
    r = solve(g, np.array([0.1, 0.2, -0.3, 0.0, 0.0, 0.01]), method="flrs")
    assert calls == [] and r.forces.shape == (g.m, 3)


# --------------------------------------------------------------------------------------
# the start map's two ways: the Cholesky factor where proved, else the SVD
# --------------------------------------------------------------------------------------
#: The agreement the Cholesky way must keep with the SVD pseudoinverse, relative to the
#: map's 2-norm (docs/design.md, "FLRS on a new grasp": about cond(G) eps <= 1e-14).
START_RTOL = 1e-13


def _weighted_gram_numpy(Pn: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``G = sum_i (s_i / s_max)^2 W''_i W''_i^T`` in numpy (eq. 2.13)."""
    m = Pn.shape[0]
    W = np.zeros((6, 3 * m))
    for i, (px, py, pz) in enumerate(Pn):
        W[:3, 3 * i : 3 * i + 3] = np.eye(3)
        W[3:, 3 * i : 3 * i + 3] = [[0, -pz, py], [pz, 0, -px], [-py, px, 0]]
    w = np.repeat((s / s.max()) ** 2, 3)
    return (W * w) @ W.T


def _both_ways(g: Grasp):
    """``(proved, cond(G), M by Cholesky, M by SVD, M of _start_map)`` of one grasp."""
    Pn = np.ascontiguousarray(g.frame.positions)
    s = np.asarray(g.engagement, dtype=np.float64)
    M_chol = np.zeros((3 * g.m, 6))
    proved = K._start_map_by_cholesky(Pn, s, M_chol)
    M_svd = np.zeros((3 * g.m, 6))
    K._start_map_by_svd(Pn, s, M_svd)
    cond = np.inf  # no engaged contact: no Gram matrix, the map is zero
    if s.max() > 0.0:
        lam = np.linalg.eigvalsh(_weighted_gram_numpy(Pn, s))
        cond = lam[-1] / lam[0] if lam[0] > 0.0 else np.inf
    return bool(proved), cond, M_chol, M_svd, K._start_map(Pn, s)


def _check_start_map(g: Grasp) -> tuple[bool, float]:
    """Assert the start map's contract on one grasp; returns ``(proved, cond(G))``."""
    proved, cond, M_chol, M_svd, M = _both_ways(g)
    if proved:
        assert cond <= 1.01 / K.START_DIRECT, cond  # the proof never claims more
        err = np.linalg.norm(M_chol - M_svd, 2) / np.linalg.norm(M_svd, 2)
        assert err <= START_RTOL, (err, cond)
        np.testing.assert_array_equal(M, M_chol)  # _start_map takes this way
        off = np.asarray(g.engagement) == 0.0
        assert not M_chol[np.repeat(off, 3)].any()  # disengaged rows exactly zero
    else:
        assert not M_chol.any()  # not proved: nothing written
        np.testing.assert_array_equal(M, M_svd)  # _start_map falls back to the SVD
    return proved, cond


@pytest.mark.parametrize("seed", range(2))
def test_start_map_by_cholesky_agrees_with_the_svd_on_random_grasps(seed):
    """This file's random grasps (m = 1..12, far origins, graded and zero engagement,
    collinear contacts): where the Cholesky way is proved it agrees with the SVD to
    1e-13 and _start_map takes it; elsewhere _start_map is the SVD's bit for bit.  The
    SVD is left for rank-deficient grasps and for full-rank ones of large condition
    (graded engagement: the weights s_i^2 span 1e-12)."""
    proved = rank_deficient = ill_conditioned = 0
    for g in _grasps(20 + seed, 150):
        ok, cond = _check_start_map(g)
        proved += ok
        rank_deficient += not ok and (cond == np.inf or cond > 1e15)
        ill_conditioned += not ok and 1e3 < cond < 1e15
    assert proved >= 50 and rank_deficient >= 10 and ill_conditioned >= 5


def test_start_map_by_cholesky_agrees_with_the_svd_on_sphere_grasps():
    """The benchmark's grasps (synthetic_grasps, m = 3..10): nearly all proved, each
    within 1e-13 of the SVD."""
    from flrs_core.datasets import synthetic_grasps

    for m in range(3, 11):
        e = synthetic_grasps(60, m, seed=m)
        proved = sum(
            _check_start_map(Grasp(e.positions[i], e.normals[i], e.friction[i]))[0]
            for i in range(60)
        )
        assert proved >= (45 if m == 3 else 55), (m, proved)


def test_start_map_near_degenerate_grasps_take_both_ways():
    """Four contacts flattened onto a plane (height t, cond(G) ~ 1/t^2) and six pulled
    onto a line: the proof accepts every grasp of cond <= 30 (its slack is a factor of
    about 2.5 on the ratio), refuses every one above 100, and the SVD takes over."""
    rng = np.random.default_rng(7)
    seen = {"proved": 0, "svd": 0}
    for trial in range(40):
        base = sphere_positions(rng.uniform(-180, 180, 4), rng.uniform(-60, 60, 4))
        for t in (1.0, 0.5, 0.2, 0.1, 0.05, 0.02, 1e-3, 1e-6, 0.0):
            P = base * np.array([1.0, 1.0, t])
            if trial % 2:  # six contacts nearly on a line instead
                P = np.stack(
                    [np.linspace(-1, 1, 6), t * rng.normal(size=6), t * rng.normal(size=6)], 1
                )
            N = -(P - P.mean(axis=0)) + 0.3 * rng.normal(size=P.shape)
            try:
                g = Grasp(P, N, 0.5)
            except Exception:  # noqa: BLE001 - a draw Grasp refuses (coincident points)
                continue
            ok, cond = _check_start_map(g)
            if cond <= 30.0:
                assert ok, cond
            seen["proved" if ok else "svd"] += 1
    assert seen["proved"] >= 40 and seen["svd"] >= 40, seen

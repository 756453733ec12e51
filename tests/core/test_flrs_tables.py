"""The compiled per-grasp set-up of FLRS (``_flrs_kernel.flrs_tables``) against the
numpy definitions it replaces (issue #15).

Bit for bit: the grasp's frame (positions, centre, length, size), normals, contact
frames (``cf_ini.m``), friction, engagement, flags, bounds, the pair directions e_ij
(``gf_ini.m``) and the range projector (the exact solver's).  To 1e-12 only: the start
map ``M = S (W''_s)#`` (eq. A.1), whose SVD and products run in numba's LAPACK/BLAS
instead of numpy's (other summation orders); and therefore the forces FLRS reaches from
it, compared here on random grasps.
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


@pytest.mark.parametrize("seed", range(3))
def test_forces_from_the_compiled_set_up_equal_the_numpy_set_up(seed):
    """FLRS from the compiled tables against FLRS from the numpy ones (the same kernel):
    the same status and iterations, forces to 1e-12 relative to their size."""
    wr = np.random.default_rng(100 + seed)
    iterations = 0
    for g in _grasps(10 + seed, 120):
        Q = wr.uniform(-1, 1, 6)
        prep = D.prepared(g)
        p = D.DEFAULT_PARAMS
        ref_geo, ref_rng = _numpy_tables(g)
        F1, m1, i1 = K.flrs_solve(Q, prep.geo, prep.rng, p.fpar, p.ipar, *prep.dummies)
        F2, m2, i2 = K.flrs_solve(Q, ref_geo, ref_rng, p.fpar, p.ipar, *prep.dummies)
        assert i1[0] == i2[0] and i1[1] == i2[1], (g, Q)
        scale = max(1.0, float(np.max(np.abs(F2))))
        np.testing.assert_allclose(F1, F2, rtol=0, atol=1e-12 * scale)
        iterations += int(i1[1])
    assert iterations > 200  # real iterations were compared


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

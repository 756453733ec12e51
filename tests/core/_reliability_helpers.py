"""Independent checks shared by the reliability tests and benchmarks/soak_core.py.

Nothing here trusts a number that flrs_core computed: validity is recomputed from the
grasp's positions, normals, friction, engagement and bi-directional flags with plain
numpy and exact rational arithmetic (the wrench residual, in the grasp's own frame, as
issue #12 defines validity), and feasibility is decided by a linear program (scipy HiGHS) on
friction pyramids, not by any solver of flrs_core.

* A pyramid *inscribed* in every cone (edges on the cone) is a subset of the cone: if
  the LP on it is feasible, the cone problem is feasible.  We ask for more (every edge
  coefficient >= ``ROBUST``, unit wrench), so that a feasible answer is not an artefact
  of the LP's 1e-7 tolerances: such an instance is *robustly feasible*.
* A pyramid *circumscribed* about an enlarged cone (friction 1.2 mu / cos(pi/K))
  contains the cone: if the LP on it is infeasible, so is the cone problem (robustly).
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from scipy.optimize import linprog

#: Tolerance of the validity test (result.WRENCH_RTOL and CONE_ATOL), with room for
#: the rounding of a recomputation.
RTOL = 1e-9 * (1.0 + 1e-6)
#: Smallest edge coefficient of a robustly feasible instance (unit wrench).
ROBUST = 1e-3
EDGES = 16
TINY = float(np.finfo(np.float64).tiny)


def grasp_frame(grasp):
    """The grasp's own frame, recomputed here: ``(c, L)`` with c the exact (rational)
    centroid of the engaged contacts (of all when none is), L the power of two with
    ``L <= d < 2 L``, d their largest distance from it (the whole grasp's size when that
    is 0).  The definition of :mod:`flrs_core.frame`, written afresh."""
    P = np.asarray(grasp.positions, dtype=np.float64)
    on = np.asarray(grasp.engagement) > 0.0
    sel = P[on] if on.any() else P
    c = [sum(Fraction(float(x)) for x in sel[:, k]) / len(sel) for k in range(3)]
    cf = np.array([float(x) for x in c])
    d = float(np.max(np.linalg.norm(sel - cf, axis=1)))
    if not d > 0.0:
        d = float(np.max(np.linalg.norm(P - P.mean(axis=0), axis=1))) or 1.0
    return c, math.ldexp(1.0, math.frexp(d)[1] - 1)


def exact_frame_residual(grasp, wrench, forces):
    """``(r, Q'')``: the residual ``W F - Q`` in the grasp's frame, ``(r_f, (r_m - c x r_f)
    / L)``, computed exactly (rational arithmetic on the doubles given, then rounded
    once per component), and the wrench there (6,), also exact then rounded."""
    F = [
        [Fraction(float(x)) for x in row]
        for row in np.asarray(forces, dtype=np.float64).reshape(grasp.m, 3)
    ]
    Q = [Fraction(float(x)) for x in np.asarray(wrench, dtype=np.float64).reshape(6)]
    P = [[Fraction(float(x)) for x in row] for row in np.asarray(grasp.positions, dtype=np.float64)]
    c, L = grasp_frame(grasp)

    def cross(a, b):
        return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]

    rf = [sum(f[k] for f in F) - Q[k] for k in range(3)]
    mom = [sum(cross(p, f)[k] for p, f in zip(P, F)) - Q[3 + k] for k in range(3)]
    Lq = Fraction(L)
    cr = cross(c, rf)
    r = rf + [(mom[k] - cr[k]) / Lq for k in range(3)]
    cq = cross(c, Q[:3])
    Qn = Q[:3] + [(Q[3 + k] - cq[k]) / Lq for k in range(3)]
    return np.array([float(x) for x in r]), np.array([float(x) for x in Qn])


def recompute(grasp, wrench, forces):
    """Residual and margins of ``forces`` recomputed independently of flrs_core.

    The residual is exact (:func:`exact_frame_residual`), in the grasp's frame (moments
    about the engaged contacts' centroid, lengths in units of the grasp's size), relative
    to ``max(||F||, ||Q''||)``: the criterion of ``flrs_core.certify``, which does not
    depend on where the origin is or on the unit of length.  Margins are homogeneous:
    forces are divided by their largest magnitude first, so 1e-300 N and 1e40 N are
    checked as well as 1 N.

    Returns
    -------
    rel_residual : ||W'' F - Q''|| / max(||F||, ||Q''||)
    margins : (m,) mu (n.f) - ||f_t|| [N] (unscaled back), +inf for bi-directional
    rel_margins : (m,) margins / max(||F||, ||Q''||)
    force_norms : (m,) ||f_i|| / max(||F||, ||Q''||)
    """
    F = np.asarray(forces, dtype=np.float64).reshape(grasp.m, 3)
    r, Qn = exact_frame_residual(grasp, wrench, F)
    s = max(float(np.max(np.abs(F))), float(np.max(np.abs(Qn))), 1e-300)
    Fs, Qs = F / s, Qn / s
    N = np.asarray(grasp.normals)
    scale = max(float(np.linalg.norm(Fs)), float(np.linalg.norm(Qs)), 1e-300)
    rel_res = float(np.linalg.norm(r / s)) / scale
    fn = np.sum(Fs * N, axis=1)
    ft = Fs - fn[:, None] * N
    rel_margin = (np.asarray(grasp.friction) * fn - np.linalg.norm(ft, axis=1)) / scale
    rel_margin = np.where(np.asarray(grasp.bidirectional), np.inf, rel_margin)
    return rel_res, rel_margin * scale * s, rel_margin, np.linalg.norm(Fs, axis=1) / scale


def _robust_norm(x):
    a = float(np.max(np.abs(x))) if np.size(x) else 0.0
    return a * float(np.linalg.norm(np.asarray(x) / a)) if a > 0.0 else 0.0


def validity_problems(grasp, wrench, forces, reported_margins=None):
    """Reasons why ``forces`` are not a valid answer (empty list: valid)."""
    F = np.asarray(forces, dtype=np.float64)
    if F.shape not in ((grasp.m, 3), (3 * grasp.m,)):
        return [f"forces have shape {F.shape}"]
    if not np.all(np.isfinite(F)):
        return ["forces are not finite"]
    rel_res, margins, rel_margin, fnorm = recompute(grasp, wrench, F)
    out = []
    # result.certify's floor: scale = max(||F||, ||Q||, float tiny), so a residual below
    # 1e-9 * 2.2e-308 N (a subnormal wrench answered with zero forces) is accepted
    true_scale = max(_robust_norm(F), _robust_norm(np.asarray(wrench, dtype=np.float64)))
    floor_ok = true_scale < TINY and rel_res * true_scale <= 1e-9 * TINY
    if not (rel_res <= RTOL or floor_ok):
        out.append(f"relative wrench residual {rel_res:.3g}")
    s = np.asarray(grasp.engagement)
    for i in range(grasp.m):
        if s[i] == 0.0 and fnorm[i] > RTOL:
            out.append(f"disengaged contact {i} carries {fnorm[i]:.3g} (relative)")
        if not (
            rel_margin[i] >= -RTOL
            or (true_scale < TINY and rel_margin[i] * true_scale >= -1e-9 * TINY)
        ):
            out.append(f"contact {i} outside its cone by {-rel_margin[i]:.3g} (relative)")
    if reported_margins is not None:
        rep = np.asarray(reported_margins, dtype=np.float64).reshape(grasp.m)
        scale = max(true_scale, 1e-300)
        for i in range(grasp.m):
            if np.isinf(margins[i]):
                if rep[i] != margins[i]:
                    out.append(
                        f"contact {i}: reported margin {rep[i]} for a bi-directional contact"
                    )
            elif not abs(rep[i] - margins[i]) <= 1e-9 * max(scale, abs(margins[i])):
                out.append(
                    f"contact {i}: reported margin {rep[i]:.6g}, recomputed {margins[i]:.6g}"
                )
    return out


def _tangents(n):
    a = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(a) < 0.5:
        a = np.cross(n, [0.0, 1.0, 0.0])
    t1 = a / np.linalg.norm(a)
    return t1, np.cross(n, t1)


def _pyramid_columns(grasp, mu_factor):
    cols = []
    for i in range(grasp.m):
        if grasp.engagement[i] == 0.0:
            continue
        p = grasp.positions[i]
        if grasp.bidirectional[i]:
            gens = [sg * np.eye(3)[a] for a in range(3) for sg in (1.0, -1.0)]
        else:
            n = grasp.normals[i]
            t1, t2 = _tangents(n)
            mu = grasp.friction[i] * mu_factor
            gens = []
            for k in range(EDGES):
                ph = 2.0 * math.pi * k / EDGES
                g = n + mu * (math.cos(ph) * t1 + math.sin(ph) * t2)
                gens.append(g / np.linalg.norm(g))
        for g in gens:
            cols.append(np.concatenate([g, np.cross(p, g)]))
    return np.array(cols).T if cols else np.zeros((6, 0))


def feasibility(grasp, wrench):
    """``"feasible"`` (robustly), ``"infeasible"`` (robustly) or ``"unknown"``."""
    Q = np.asarray(wrench, dtype=np.float64)
    qn = float(np.linalg.norm(Q))
    if qn == 0.0:
        return "feasible"
    q = Q / qn
    A = _pyramid_columns(grasp, 1.0)
    if A.shape[1]:
        r = linprog(np.zeros(A.shape[1]), A_eq=A, b_eq=q, bounds=(ROBUST, None), method="highs")
        if r.status == 0:
            return "feasible"
    B = _pyramid_columns(grasp, 1.2 / math.cos(math.pi / EDGES))
    if B.shape[1] == 0:
        return "infeasible"
    r = linprog(np.zeros(B.shape[1]), A_eq=B, b_eq=q, bounds=(0.0, None), method="highs")
    if r.status == 2:
        # and not merely by rounding: the residual of the best nonnegative fit is large
        fit = linprog(
            np.concatenate([np.zeros(B.shape[1]), np.ones(12)]),
            A_eq=np.hstack([B, np.eye(6), -np.eye(6)]),
            b_eq=q,
            bounds=(0.0, None),
            method="highs",
        )
        if fit.status == 0 and fit.fun > 1e-4:
            return "infeasible"
    return "unknown"


def certificate_problems(grasp, wrench, d, tol=1e-6):
    """Check an infeasibility certificate d (cone shift 0): d.Q > 0 and W_i^T d in the
    polar of every engaged cone (zero for bi-directional contacts)."""
    d = np.asarray(d, dtype=np.float64).reshape(6)
    Q = np.asarray(wrench, dtype=np.float64)
    dn = float(np.linalg.norm(d))
    if not dn > 0.0:
        return ["certificate is zero"]
    d = d / dn
    out = []
    gamma = float(d @ Q)
    if not gamma > 0.0:
        out.append(f"d.Q = {gamma:.3g} is not positive")
    for i in range(grasp.m):
        if grasp.engagement[i] == 0.0:
            continue
        y = d[:3] + np.cross(d[3:], grasp.positions[i])  # W_i^T d
        if grasp.bidirectional[i]:
            if np.linalg.norm(y) > tol * max(gamma, 1e-300) + tol:
                out.append(f"bi-directional contact {i}: W_i^T d = {y}")
            continue
        n = grasp.normals[i]
        yn = float(y @ n)
        yt = float(np.linalg.norm(y - yn * n))
        # polar of {||f_t|| <= mu f_n}: y.f <= f_n (y_n + mu ||y_t||) <= 0, so y_n + mu ||y_t|| <= 0
        if yn + grasp.friction[i] * yt > tol:
            out.append(f"contact {i}: W_i^T d not in the polar cone (y_n {yn:.3g}, |y_t| {yt:.3g})")
    return out


# ----------------------------------------------------------------------------------
# random grasps, made here (independently of flrs_core.random_grasps)
# ----------------------------------------------------------------------------------
KINDS = ("sphere", "box", "one-sided", "coplanar", "ellipsoid")


def make_grasp(grasp_cls, seed, m, kind="sphere", *, engagement=False, bidirectional=False):
    """A reproducible random grasp: ``m`` contacts with inward normals on a shape."""
    rng = np.random.default_rng(seed)
    for _ in range(100):
        if kind in ("sphere", "ellipsoid", "one-sided"):
            u = rng.normal(size=(m, 3))
            u /= np.linalg.norm(u, axis=1)[:, None]
            if kind == "one-sided":
                axis = rng.normal(size=3)
                axis /= np.linalg.norm(axis)
                u = np.where((u @ axis)[:, None] < 0.2, -u, u)
            axes = (
                rng.uniform(0.3, 1.5, size=3)
                if kind == "ellipsoid"
                else np.ones(3) * rng.uniform(0.05, 2.0)
            )
            P = u * axes
            N = -P / axes**2
        elif kind == "box":
            h = rng.uniform(0.05, 1.0, size=3)
            P = rng.uniform(-1.0, 1.0, size=(m, 3)) * h
            N = np.zeros((m, 3))
            ax = rng.integers(0, 3, size=m)
            sg = rng.choice((-1.0, 1.0), size=m)
            for j in range(m):
                P[j, ax[j]] = sg[j] * h[ax[j]]
                N[j, ax[j]] = -sg[j]
        else:  # coplanar: all contacts in z = 0 on a circle, normals tilted randomly inward
            phi = rng.uniform(0.0, 2.0 * math.pi, size=m)
            P = np.column_stack((np.cos(phi), np.sin(phi), np.zeros(m)))
            N = -P + rng.uniform(-0.5, 0.5, size=(m, 3)) * np.array([0.0, 0.0, 1.0])
        d = np.linalg.norm(P[:, None] - P[None], axis=2)
        np.fill_diagonal(d, np.inf)
        if d.min() > 0.05 * np.max(np.abs(P)):
            break
    mu = rng.uniform(0.15, 1.2, size=m)
    kw = {}
    if engagement:
        s = rng.uniform(0.0, 1.0, size=m)
        s[rng.uniform(size=m) < 0.3] = 1.0
        s[rng.uniform(size=m) < 0.1] = 0.0
        kw["engagement"] = s
    if bidirectional:
        kw["bidirectional"] = rng.uniform(size=m) < 0.25
    return grasp_cls(P, N, mu, **kw)


def make_wrench(seed, scale=1.0):
    rng = np.random.default_rng([seed, 7])
    return rng.uniform(-1.0, 1.0, size=6) * scale


def range_certificate_problems(grasp, wrench, d, tol=1e-9):
    """Check FLRS's infeasibility certificate: a wrench outside the range of the engaged
    contacts' grasp matrix.  ``W_i^T d = d_f + d_m x p_i`` must vanish for every engaged
    contact (to ``tol`` relative to ``|d_f| + |d_m| |p_i|``), and ``d . Q > 0``.  Stronger
    than :func:`certificate_problems` (which accepts any d in the polar cones)."""
    d = np.asarray(d, dtype=np.float64).reshape(6)
    Q = np.asarray(wrench, dtype=np.float64).reshape(6)
    if not np.all(np.isfinite(d)) or not np.any(d):
        return [f"certificate {d} is zero or not finite"]
    out = []
    P = np.asarray(grasp.positions)
    for i in range(grasp.m):
        if grasp.engagement[i] == 0.0:
            continue
        y = d[:3] + np.cross(d[3:], P[i])
        size = np.linalg.norm(d[:3]) + np.linalg.norm(d[3:]) * np.linalg.norm(P[i])
        if not np.linalg.norm(y) <= tol * size:
            out.append(f"engaged contact {i}: |W_i^T d| = {np.linalg.norm(y):.3g} of {size:.3g}")
    if not float(d @ Q) > 0.0:
        out.append(f"d . Q = {float(d @ Q):.3g} is not positive")
    return out


def in_engaged_range(grasp, wrench, rtol=1e-9):
    """True when least squares on the engaged contacts' grasp matrix reproduces Q to
    ``rtol`` (numpy lstsq, independent of flrs_core's range test)."""
    on = np.asarray(grasp.engagement) > 0.0
    Q = np.asarray(wrench, dtype=np.float64)
    if not on.any():
        return not np.any(Q)
    P = np.asarray(grasp.positions)[on]
    W = np.zeros((6, 3 * P.shape[0]))
    for i, p in enumerate(P):
        W[:3, 3 * i : 3 * i + 3] = np.eye(3)
        W[3:, 3 * i : 3 * i + 3] = [[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]]
    x = np.linalg.lstsq(W, Q, rcond=None)[0]
    return bool(np.linalg.norm(W @ x - Q) <= rtol * max(np.linalg.norm(Q), 1e-300))


def exact_certificate_problems(grasp, wrench, d, tol=1e-6):
    """:func:`certificate_problems` without the cancellation of far-away moments:
    ``y_i = W_i^T d = d_f + d_m x p_i`` and ``d . Q`` are computed exactly (rational
    arithmetic on the given doubles) and the polar-cone test is relative to ``||d''||``,
    d in the grasp's frame (:func:`grasp_frame`), so that a certificate of a grasp 1e6 grasp sizes
    from the origin (where ``d_f`` nearly cancels ``d_m x p_i``) is judged as one near the
    origin."""
    d = np.asarray(d, dtype=np.float64).reshape(6)
    if not np.all(np.isfinite(d)) or not np.any(d):
        return [f"certificate {d} is zero or not finite"]
    D = [Fraction(float(x)) for x in d]
    Q = [Fraction(float(x)) for x in np.asarray(wrench, dtype=np.float64).reshape(6)]
    ys = []
    for i in range(grasp.m):
        if grasp.engagement[i] == 0.0:
            continue
        p = [Fraction(float(x)) for x in grasp.positions[i]]
        y = [
            D[0] + D[4] * p[2] - D[5] * p[1],
            D[1] + D[5] * p[0] - D[3] * p[2],
            D[2] + D[3] * p[1] - D[4] * p[0],
        ]
        ys.append((i, np.array([float(v) for v in y])))
    gamma = float(sum(a * b for a, b in zip(D, Q)))
    out = [] if gamma > 0.0 else [f"d.Q = {gamma:.3g} is not positive"]
    # d in the grasp's frame, d'' = (d_f + d_m x c, L d_m): y_i = d''_f + d''_m x q_i with
    # |q_i| <= 2, so ||d''|| is the scale of every y_i
    c, L = grasp_frame(grasp)
    dm_c = [D[4] * c[2] - D[5] * c[1], D[5] * c[0] - D[3] * c[2], D[3] * c[1] - D[4] * c[0]]
    dn = [float(D[k] + dm_c[k]) for k in range(3)] + [float(D[3 + k]) * L for k in range(3)]
    scale = max(float(np.linalg.norm(dn)), 1e-300)
    for i, y in ys:
        y = y / scale
        if grasp.bidirectional[i]:
            if np.linalg.norm(y) > tol:
                out.append(f"bi-directional contact {i}: W_i^T d = {y} (relative)")
            continue
        n = grasp.normals[i]
        yn = float(y @ n)
        yt = float(np.linalg.norm(y - yn * n))
        if yn + grasp.friction[i] * yt > tol:
            out.append(f"contact {i}: W_i^T d not in the polar cone (y_n {yn:.3g}, |y_t| {yt:.3g})")
    return out


def dual_bound_gap(grasp, wrench, forces, dual):
    """``(p - g) / p`` for weights None and cone shift 0, recomputed here: ``p`` the
    weighted objective ``1/2 sum_i w_i ||f_i||^2`` of ``forces`` (``w_i = (max s /
    s_i)^2``), ``g`` the Lagrange dual function at ``dual`` (weak duality: the optimum
    lies in ``[g, p]``, so the weighted norm of ``forces`` exceeds the minimum by at most
    half this).  Object frame; for grasps near the origin."""
    F = np.asarray(forces, dtype=np.float64).reshape(grasp.m, 3)
    lam = np.asarray(dual, dtype=np.float64).reshape(6)
    Q = np.asarray(wrench, dtype=np.float64).reshape(6)
    s = np.asarray(grasp.engagement, dtype=np.float64)
    on = s > 0.0
    p = g = 0.0
    g = float(lam @ Q)
    for i in np.flatnonzero(on):
        w = (s.max() / s[i]) ** 2
        y = lam[:3] + np.cross(lam[3:], grasp.positions[i])
        z = y / w
        if grasp.bidirectional[i]:
            f = z
        else:  # projection onto the friction cone, from its definition
            n = grasp.normals[i]
            mu = grasp.friction[i]
            zn = float(z @ n)
            zt = z - zn * n
            t = float(np.linalg.norm(zt))
            if t <= mu * zn:
                f = z
            elif mu * t <= -zn:
                f = np.zeros(3)
            else:
                a = (zn + mu * t) / (1.0 + mu * mu)
                f = a * n + (a * mu / t) * zt
        p += 0.5 * w * float(F[i] @ F[i])
        g += 0.5 * w * float(f @ f) - float(y @ f)
    return (p - g) / p if p > 0.0 else 0.0

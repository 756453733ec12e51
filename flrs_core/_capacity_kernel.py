"""Compiled kernel of :func:`flrs_core.model.wrench_capacity`: the capacity as the
minimum of the support function on a hyperplane, by smoothed Newton with continuation.

With every engaged contact under a finite ceiling, the admissible set ``A`` is compact
and ``S = {W F + T tau : (F, tau) in A}`` (the holdable wrenches) is a compact convex
set with support function ``sigma(d) = sum_i h_i(W_i^T d)`` (closed form per contact,
:func:`flrs_core.model.support_function`).  For a unit wrench direction ``q``:

    capacity = max { t >= 0 : t q in S } = min { sigma(d) : d . q = 1 }

when the set of holdable multiples is not empty (a separating hyperplane argument), and
a ``d`` with ``d . q = 1`` and ``sigma(d) < 0`` proves that it is empty.  ``sigma`` is
convex and piecewise smooth; it is smoothed (``|x| -> sqrt(x^2 + e^2)``,
``max(s, 0) -> e log(1 + exp(s / e))``) and minimized by Newton's method on the
hyperplane, with ``e`` lowered tenfold per stage.  The gradient of the smoothed function
is the wrench of admissible forces (per contact ``f = phi' (n + mu u)``, ``|u| < 1``,
``phi'`` in ``[lo, hi]``, ``|tau| <= gamma phi'``), so at its stationary point
``grad = lam q`` the multiplier ``lam`` is a holdable multiple: a lower bound, and
``sigma(d)`` (unsmoothed) an upper bound.  The kernel returns both; the caller accepts
the answer only when they agree (else it asks Clarabel).  docs/design.md, "The contact
model and wrench capacity".

Arrays, all in the grasp's frame with forces in units of the force scale:
``q`` (m, 3) positions, ``n`` (m, 3) unit normals, ``mu``, ``gam`` (gamma / L), ``lo``,
``hi`` (m,), ``kind`` (m,) int (0 off, 1 cone, 2 bi-directional with a ceiling),
``B`` (6, r) orthonormal basis of the range of the model's wrench map and ``Bt`` its
transpose (both C-contiguous), ``qhat`` (6,) unit wrench in that range.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (its cache locator, before the first @njit)

#: Kernel status codes.
CAP_OK = 0
CAP_EMPTY = 1  # sigma(d) < 0 at some d with d . q = 1: no t >= 0 is holdable
CAP_FAILED = 2

E_START = 1e-1
E_STOP = 1e-11
E_FACTOR = 0.02
STAGE_ITERATIONS = 25


@njit(cache=True, nogil=True, error_model="numpy")
def _softplus(s, e):
    """``e log(1 + exp(s / e))`` without overflow, and its first two derivatives."""
    z = s / e
    if z > 0.0:
        ez = math.exp(-z)
        sp = s + e * math.log1p(ez)
        sig = 1.0 / (1.0 + ez)
    else:
        ez = math.exp(z)
        sp = e * math.log1p(ez)
        sig = ez / (1.0 + ez)
    return sp, sig, sig * (1.0 - sig) / e


@njit(cache=True, nogil=True, error_model="numpy")
def _add_jt_h_j(J, H, scale, HJ, out):
    """``out += scale J^T H J`` for J (3, 6), H (3, 3) symmetric; HJ is scratch."""
    for a in range(3):
        for k in range(6):
            HJ[a, k] = H[a, 0] * J[0, k] + H[a, 1] * J[1, k] + H[a, 2] * J[2, k]
    for j in range(6):
        for k in range(j, 6):
            v = scale * (J[0, j] * HJ[0, k] + J[1, j] * HJ[1, k] + J[2, j] * HJ[2, k])
            out[j, k] += v
            if k != j:
                out[k, j] += v


@njit(cache=True, nogil=True, error_model="numpy")
def smoothed_support(d, q, n, mu, gam, lo, hi, kind, e, grad, hess, want):
    """sigma_e(d) (e > 0) or sigma(d) (e == 0); with ``want`` (and e > 0) fills ``grad``
    (6,) and ``hess`` (6, 6) (the gradient is the wrench of the admissible forces of the
    smoothed maximizer)."""
    m = q.shape[0]
    total = 0.0
    if want:
        grad[:] = 0.0
        hess[:, :] = 0.0
    y = np.empty(3)
    yt = np.empty(3)
    gy = np.empty(3)
    J = np.zeros((3, 6))
    gd = np.empty(6)
    Hy = np.empty((3, 3))
    HJ = np.empty((3, 6))
    J[0, 0] = J[1, 1] = J[2, 2] = 1.0
    for i in range(m):
        if kind[i] == 0:
            continue
        # y = W_i^T d = d_f + d_m x q_i = J d,  J = [I, -[q_i]x]
        qx, qy, qz = q[i, 0], q[i, 1], q[i, 2]
        J[0, 4], J[0, 5] = qz, -qy
        J[1, 3], J[1, 5] = -qz, qx
        J[2, 3], J[2, 4] = qy, -qx
        for a in range(3):
            y[a] = J[a, 0] * d[0] + J[a, 1] * d[1] + J[a, 2] * d[2]
            y[a] += J[a, 3] * d[3] + J[a, 4] * d[4] + J[a, 5] * d[5]
        if kind[i] == 2:  # bi-directional under a ceiling: hi ||y||
            r2 = y[0] * y[0] + y[1] * y[1] + y[2] * y[2]
            if e == 0.0:
                total += hi[i] * math.sqrt(r2)
                continue
            r = math.sqrt(r2 + e * e)
            total += hi[i] * r
            if not want:
                continue
            for a in range(3):
                gy[a] = hi[i] * y[a] / r
                for b in range(3):
                    Hy[a, b] = hi[i] * ((1.0 if a == b else 0.0) - y[a] * y[b] / (r * r)) / r
            for j in range(6):
                grad[j] += J[0, j] * gy[0] + J[1, j] * gy[1] + J[2, j] * gy[2]
            _add_jt_h_j(J, Hy, 1.0, HJ, hess)
            continue
        nx, ny, nz = n[i, 0], n[i, 1], n[i, 2]
        yn = y[0] * nx + y[1] * ny + y[2] * nz
        yt[0], yt[1], yt[2] = y[0] - yn * nx, y[1] - yn * ny, y[2] - yn * nz
        t2 = yt[0] * yt[0] + yt[1] * yt[1] + yt[2] * yt[2]
        ytau = nx * d[3] + ny * d[4] + nz * d[5]
        if e == 0.0:
            s = yn + mu[i] * math.sqrt(t2) + gam[i] * abs(ytau)
            total += hi[i] * s if s > 0.0 else lo[i] * s
            continue
        rt = math.sqrt(t2 + e * e)
        rtau = math.sqrt(ytau * ytau + e * e)
        s = yn + mu[i] * rt + gam[i] * rtau
        sp, sig, dsig = _softplus(s, e)
        span = hi[i] - lo[i]
        total += lo[i] * s + span * sp
        if not want:
            continue
        p1 = lo[i] + span * sig  # phi'(s), the normal force of the maximizer
        p2 = span * dsig  # phi''(s)
        # grad_d s = J^T (n + mu yt / rt) + (gam ytau / rtau) (0, n)
        for a in range(3):
            gy[a] = n[i, a] + mu[i] * yt[a] / rt
        vt = gam[i] * ytau / rtau
        for j in range(6):
            gd[j] = J[0, j] * gy[0] + J[1, j] * gy[1] + J[2, j] * gy[2]
        gd[3] += vt * nx
        gd[4] += vt * ny
        gd[5] += vt * nz
        for j in range(6):
            grad[j] += p1 * gd[j]
        # Hessian of s in y: mu (I - n n^T - yt yt^T / rt^2) / rt; in ytau: gam e^2 / rtau^3
        for a in range(3):
            for b in range(3):
                Hy[a, b] = (
                    mu[i]
                    * ((1.0 if a == b else 0.0) - n[i, a] * n[i, b] - yt[a] * yt[b] / (rt * rt))
                    / rt
                )
        htau = gam[i] * e * e / (rtau * rtau * rtau)
        _add_jt_h_j(J, Hy, p1, HJ, hess)
        for j in range(6):
            for k in range(6):
                hess[j, k] += p2 * gd[j] * gd[k]
        for j in range(3):
            for k in range(3):
                hess[3 + j, 3 + k] += p1 * htau * n[i, j] * n[i, k]
    return total


@njit(cache=True, nogil=True, error_model="numpy")
def _lift(B, w, d):
    """``d = B w`` for B (6, r)."""
    for j in range(6):
        acc = 0.0
        for a in range(w.shape[0]):
            acc += B[j, a] * w[a]
        d[j] = acc


@njit(cache=True, nogil=True, error_model="numpy")
def _solve_in_place(K, x):
    """Solve ``K z = x`` (n x n, small) by Gaussian elimination with partial pivoting,
    overwriting K and leaving z in x; False if K is singular."""
    n = x.shape[0]
    for col in range(n):
        piv = col
        best = abs(K[col, col])
        for r in range(col + 1, n):
            if abs(K[r, col]) > best:
                best, piv = abs(K[r, col]), r
        if best == 0.0:
            return False
        if piv != col:
            for k in range(n):
                K[col, k], K[piv, k] = K[piv, k], K[col, k]
            x[col], x[piv] = x[piv], x[col]
        for r in range(col + 1, n):
            f = K[r, col] / K[col, col]
            if f != 0.0:
                for k in range(col, n):
                    K[r, k] -= f * K[col, k]
                x[r] -= f * x[col]
    for col in range(n - 1, -1, -1):
        acc = x[col]
        for k in range(col + 1, n):
            acc -= K[col, k] * x[k]
        x[col] = acc / K[col, col]
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def capacity_newton(q, n, mu, gam, lo, hi, kind, B, Bt, qhat, rtol):
    """``(status, lower, upper, iterations)``: bounds on ``min { sigma(d) : d . qhat = 1 }``
    (module docstring); ``status`` CAP_OK when ``upper - lower <= rtol max(upper, 1e-300)``
    and the stationarity residual is below rtol, CAP_EMPTY with a proof that no multiple
    is holdable, CAP_FAILED otherwise."""
    r = B.shape[1]
    w = np.zeros(r)  # d = B w; start at d = qhat (d . qhat = 1)
    for k in range(r):
        w[k] = B[0, k] * qhat[0] + B[1, k] * qhat[1] + B[2, k] * qhat[2]
        w[k] += B[3, k] * qhat[3] + B[4, k] * qhat[4] + B[5, k] * qhat[5]
    c = w.copy()  # the constraint w . c = 1 (B orthonormal, qhat in range: |c| = 1)
    grad = np.empty(6)
    hess = np.empty((6, 6))
    g0 = np.empty(6)
    h0 = np.empty((6, 6))
    K = np.empty((r + 1, r + 1))
    rhs = np.empty(r + 1)
    e = E_START
    its = 0
    lam = 0.0
    res = math.inf
    upper = math.inf
    lower = -math.inf
    d = np.empty(6)
    dt = np.empty(6)
    wt = np.empty(r)
    gw = np.empty(r)
    Hw = np.empty((r, r))
    HB = np.empty((6, r))
    while True:
        for _ in range(STAGE_ITERATIONS):
            its += 1
            _lift(B, w, d)
            f = smoothed_support(d, q, n, mu, gam, lo, hi, kind, e, grad, hess, True)
            for a in range(r):  # gw = B^T grad, Hw = B^T H B
                acc = 0.0
                for j in range(6):
                    acc += Bt[a, j] * grad[j]
                gw[a] = acc
            for j in range(6):
                for b in range(r):
                    acc = 0.0
                    for k in range(6):
                        acc += hess[j, k] * B[k, b]
                    HB[j, b] = acc
            for a in range(r):
                for b in range(r):
                    acc = 0.0
                    for j in range(6):
                        acc += Bt[a, j] * HB[j, b]
                    Hw[a, b] = acc
            tr = 0.0
            for k in range(r):
                tr += Hw[k, k]
            reg = 1e-13 * tr / r + 1e-300
            for a in range(r):
                for b in range(r):
                    K[a, b] = Hw[a, b] + (reg if a == b else 0.0)
                K[a, r] = c[a]
                K[r, a] = c[a]
                rhs[a] = -gw[a]
            K[r, r] = 0.0
            rhs[r] = 0.0
            if not _solve_in_place(K, rhs):
                break
            dw = rhs[:r].copy()
            lam = -rhs[r]
            # stationarity residual of the current point: gw - lam c
            res = 0.0
            for a in range(r):
                res += (gw[a] - lam * c[a]) ** 2
            res = math.sqrt(res)
            dec = 0.0  # Newton decrement^2 (>= 0 for a PSD Hessian)
            for a in range(r):
                dec -= gw[a] * dw[a]
            if dec <= 1e-30 * max(abs(f), 1.0) or res <= 1e-14 * max(abs(lam), 1.0):
                break
            # near the minimum the decrease is below the rounding of f: then a step
            # that does not increase f beyond rounding is taken (Newton's local phase)
            local = dec <= 1e-13 * max(abs(f), 1.0)
            step = 1.0
            while step > 1e-12:
                for a in range(r):
                    wt[a] = w[a] + step * dw[a]
                _lift(B, wt, dt)
                ft = smoothed_support(dt, q, n, mu, gam, lo, hi, kind, e, g0, h0, False)
                if ft <= f - 0.25 * step * dec or (local and ft <= f + 4e-16 * abs(f)):
                    break
                step *= 0.5
            if step <= 1e-12:
                break
            w[:] = wt
        _lift(B, w, d)
        up = smoothed_support(d, q, n, mu, gam, lo, hi, kind, 0.0, g0, h0, False)
        upper = min(upper, up)
        if upper < -rtol:
            return CAP_EMPTY, lam, upper, its
        # the stage's holdable multiple: admissible forces hold lam qhat + B residual
        if res <= rtol * max(abs(lam), 1.0) and lam > lower:
            lower = lam
        if upper - lower <= rtol * max(upper, 1e-300) + 1e-14 or e <= E_STOP:
            break
        e *= E_FACTOR
    if upper - lower <= rtol * max(upper, 1e-300) + 1e-14:
        return CAP_OK, lower, upper, its
    return CAP_FAILED, lower, upper, its

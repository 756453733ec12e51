"""The compiled kernel of the exact solver: semismooth Newton on the Lagrange dual.

This is the one place in :mod:`flrs_core.exact` that gives up readability for speed
(house style).  Every helper below states the mathematics it implements.  Its inputs
are the packed per-grasp model of :mod:`flrs_core._grasp_kernel` (laid out as
:mod:`flrs_core._model_layout` says); its callers are the entry points of
:mod:`flrs_core._result_pages` (:func:`~flrs_core._result_pages.dual_newton`, one
wrench into a result slot; :func:`~flrs_core._result_pages.dual_newton_batch`, k
wrenches) and the loops of :mod:`flrs_core._many_kernel`, all thin loops over the same
:func:`_solve_one` on the same scratch, so that a batch row is bit for bit the single
call.

Problem (Nakamura's optimum, seed eqs. 2.30-2.32, with weights and shifted cones)
----------------------------------------------------------------------------------
::

    minimize    1/2 sum_i w_i ||f_i||^2
    subject to  sum_i W_i f_i = Q,        W_i = [I3; P_i]  (6 x 3), eq. (2.13)
                f_i in C_i = c_i n_i + K_i,  K_i = {f : ||f - (n_i.f) n_i|| <= mu_i n_i.f}

``c_i >= 0`` moves the cone apex inward along the normal (the seed's convergence
offset); a bi-directional contact has ``C_i = R^3`` (appendix A.3); a disengaged one
``C_i = {0}`` (appendix A.1).

Dual (Boyd & Wegbreit, IEEE T-RO 23(6), 2007)
----------------------------------------------
For a multiplier ``l`` (6,), with ``y_i = W_i^T l = l_f + l_m x p_i``::

    f_i(l) = argmin_{f in C_i} 1/2 w_i ||f||^2 - y_i.f = c_i n_i + Pi_K(y_i / w_i - c_i n_i)
    g(l)   = l.Q + sum_i (1/2 w_i ||f_i(l)||^2 - y_i.f_i(l))          (concave, C^1)
    grad g = Q - W F(l)

so ``max g`` gives the optimum ``F(l*)`` with ``W F(l*) = Q``.  The generalized
Hessian of ``-g`` is ``H = sum_i (1/w_i) W_i J_i W_i^T``, ``J_i`` the Jacobian of the
cone projection.  Newton step ``(H + rho I) dl = grad g`` (Levenberg ``rho`` keeps it
defined where ``H`` is singular), Armijo line search on ``g``.

Infeasibility
-------------
If no admissible ``F`` exists, ``g`` is unbounded above.  The least residual
``r* = Q - W F`` over admissible F (the projection of Q onto the polar of
``sum_i W_i C_i``) is a Farkas certificate: ``W_i^T r*`` lies in the polar cone of
every cone contact, is 0 for bi-directional ones, and
``r*.Q - sum_i c_i n_i.W_i^T r* = ||r*||^2 > 0``.  The kernel reaches it along the
Tikhonov path ``l(rho_T) = argmax g(l) - rho_T/2 ||l||^2``: ``rho_T l(rho_T) -> r*``
with error O(rho_T), and the filtered candidate ``(H + rho_T I)^-1 l`` with error
O(rho_T^2).  Candidates are tested by :func:`certificate_quality`; a proof is only
reported when one passes.
Cost
----
The warm-start loop of a controller (about 2 Newton steps per tick) costs: one full
evaluation (F, gradient, Hessian), one gradient-only evaluation (the point expected to
be the last, :data:`GRAD_ONLY`), two 6 x 6 L D L^T solves and the final check; the
first evaluation is reused from the previous tick.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (its cache locator, before the first @njit)
from ._frame_kernel import (
    EPS,
    add_contact_wrench,
    dual_to_frame,
    frame_wrench,
    minus_cross,
    sub_contact_wrench,
)
from ._model_layout import (
    CODE_BAD_INPUT,
    CODE_CONVERGED,
    CODE_FAILED,
    CODE_INFEASIBLE,
    CODE_NOT_CONVERGED,
    CONTACT_CONE,
    CONTACT_FREE,
    CONTACT_OFF,
    G_EXT,
    G_GAMMA,
    G_HI,
    G_LO,
    GEO_COLUMNS,
    O_B0,
    O_CERT_TOL,
    O_CONE_ATOL,
    O_CX,
    O_CY,
    O_CZ,
    O_EXT,
    O_GEO,
    O_HS,
    O_L,
    O_LINV,
    O_LOMAX,
    O_LONORM,
    O_M,
    O_M0,
    O_NCONE,
    O_PNULL,
    O_QLIMIT,
    O_RANKDEF,
    O_WRENCH_RTOL,
    R_A,
    R_BS,
    R_C1,
    R_C2,
    R_CD,
    R_CERT,
    R_CL,
    R_DL,
    R_G1,
    R_G2,
    R_GPHI,
    R_H1,
    R_H2,
    R_L,
    R_LTRY,
    R_Q,
    R_QR,
    R_TMP,
    R_WOFF,
)
from .constants import RANGE_RTOL as NULL_TOL

__all__ = [
    "cone_projection",
    "model_projection",
    "ball_projection",
    "certificate_quality",
    "certificate_verdict",
]


#: Levenberg parameter of plain Newton: rho = hs * clip(LM_COEF ||grad|| / fscale).
LM_COEF = 1e-8
LM_MIN = 1e-14
LM_MAX = 1e-3
#: Plain Newton iterations before the Tikhonov continuation starts.
PLAIN_ITERATIONS = 15
#: Continuation: rho_T = rho_1 * TIKHONOV_FACTOR**(j - 1), j = 1..TIKHONOV_STAGES, with
#: rho_1 = min(hs * TIKHONOV_FACTOR, TIKHONOV_START * ||grad g(l)|| / ||l||) at the end of
#: the plain phase (see :func:`_solve_one`).
TIKHONOV_FACTOR = 1e-3
TIKHONOV_STAGES = 4
TIKHONOV_START = 0.03
STAGE_ITERATIONS = 8
#: A stage ends when ||grad phi|| <= STAGE_TOL * fscale.
STAGE_TOL = 1e-9
#: A residual counts as stalled (infeasibility suspected) unless it shrank by this.
STALL_RATIO = 0.25
# NULL_TOL (constants.RANGE_RTOL): relative size above which a wrench component outside
# range(W) is not rounding.
#: A trial point is evaluated without the Hessian when ||grad g|| <= GRAD_ONLY fscale at
#: the current point (plain Newton): quadratic convergence makes it the last one.
GRAD_ONLY = 1e-6
#: Rounding floor of the dual gradient: ||grad g|| <= ROUNDING_FLOOR * eps * hs * ||l||
#: counts as converged (see :func:`_maximize`).
ROUNDING_FLOOR = 4.0
#: Plain Newton whose ||grad g|| is within the certify residual and within
#: FLOOR_STALL * eps * hs * ||l||, and has not reached a new minimum for FLOOR_PATIENCE
#: iterations, is at its rounding floor: converged (see :func:`_maximize`).
FLOOR_PATIENCE = 4
FLOOR_STALL = 1024.0
#: The first Newton step of a phase, if longer than STEP_BOUND * max(||l||, fscale), is
#: shortened to that length (its direction kept) before the line search (see
#: :func:`_maximize`).
STEP_BOUND = 20.0


@njit(cache=True, error_model="numpy", inline="always")
def _dot6(S, r, q):
    """``S[r] . S[q]``, the dot product of two rows (6,) of the scratch."""
    return (
        S[r, 0] * S[q, 0]
        + S[r, 1] * S[q, 1]
        + S[r, 2] * S[q, 2]
        + S[r, 3] * S[q, 3]
        + S[r, 4] * S[q, 4]
        + S[r, 5] * S[q, 5]
    )


@njit(cache=True, error_model="numpy", inline="always")
def _norm6(S, r):
    """``||S[r]||``, the Euclidean norm of a row (6,) of the scratch."""
    return math.sqrt(_dot6(S, r, r))


@njit(cache=True, error_model="numpy", inline="always")
def _row6(S, r):
    """Row ``r`` of the scratch ``S`` as six numbers (a wrench or multiplier, (6,))."""
    return S[r, 0], S[r, 1], S[r, 2], S[r, 3], S[r, 4], S[r, 5]


@njit(cache=True, error_model="numpy", inline="always")
def _position(model, o):
    """The position ``p_i`` (3,) [L, grasp frame] of the contact whose geometry row
    starts at ``o``."""
    return model[o], model[o + 1], model[o + 2]


@njit(cache=True, error_model="numpy", inline="always")
def _normal(model, o):
    """The unit inward normal ``n_i`` (3,) of the contact whose geometry row starts at
    ``o``."""
    return model[o + 3], model[o + 4], model[o + 5]


@njit(cache=True, error_model="numpy", inline="always")
def _transpose_map(l0, l1, l2, l3, l4, l5, px, py, pz):
    """``y = W_i^T l = l_f + l_m x p_i`` (3,) of a multiplier ``l`` (6,), ``p_i`` (3,)."""
    return l0 + l4 * pz - l5 * py, l1 + l5 * px - l3 * pz, l2 + l3 * py - l4 * px


@njit(cache=True, error_model="numpy", inline="always")
def _outer3(a, x, y, z):
    """The lower triangle ``(00, 10, 11, 20, 21, 22)`` of ``a x x^T`` (3 x 3), ``x`` (3,)."""
    return a * x * x, a * y * x, a * y * y, a * z * x, a * z * y, a * z * z


@njit(cache=True, error_model="numpy", inline="always")
def _add_lower3(h00, h10, h11, h20, h21, h22, j00, j10, j11, j20, j21, j22):
    """``H + J`` on lower triangles of 3 x 3 matrices (6 numbers each, as :func:`_outer3`)."""
    return h00 + j00, h10 + j10, h11 + j11, h20 + j20, h21 + j21, h22 + j22


@njit(cache=True, error_model="numpy", inline="always")
def _add_outer3(j00, j10, j11, j20, j21, j22, a, x, y, z):
    """``J + a x x^T`` on lower triangles (6 numbers, as :func:`_outer3`)."""
    t00, t10, t11, t20, t21, t22 = _outer3(a, x, y, z)
    return _add_lower3(j00, j10, j11, j20, j21, j22, t00, t10, t11, t20, t21, t22)


@njit(cache=True, error_model="numpy", inline="always")
def _normal_split(nx, ny, nz, zx, zy, zz):
    """``(s, vx, vy, vz, r)``: the normal component ``s = n.z`` of ``z`` (3,) along the
    unit ``n`` (3,), its tangential part ``v = z - s n`` (3,) and ``r = ||v||``."""
    s = nx * zx + ny * zy + nz * zz
    vx = zx - s * nx
    vy = zy - s * ny
    vz = zz - s * nz
    return s, vx, vy, vz, math.sqrt(vx * vx + vy * vy + vz * vz)


@njit(cache=True, error_model="numpy")
def cone_projection(mu, nx, ny, nz, zx, zy, zz):
    """Euclidean projection of ``z`` onto ``K = {f : ||f_t|| <= mu f_n}`` (closed form).

    With ``s = n.z``, ``v = z - s n``, ``r = ||v||``::

        r <= mu s       ->  z                                  (inside, J = I)
        mu r <= -s      ->  0                                  (polar cone, J = 0)
        otherwise       ->  (s + mu r)/(1 + mu^2) (n + mu v/r)  (boundary)

    On the boundary ``J = (u u^T + mu (s + mu r)/r e e^T) / (1 + mu^2)`` with
    ``u = n + mu v/r`` and ``e = n x v/r``.

    Returns ``(hx, hy, hz, case, s, r, vx, vy, vz)``, case 0 inside, 1 polar,
    2 boundary, ``v`` the tangential part of ``z`` (object frame).
    """
    s, vx, vy, vz, r = _normal_split(nx, ny, nz, zx, zy, zz)
    if r <= mu * s:
        return zx, zy, zz, 0, s, r, vx, vy, vz
    if mu * r <= -s:
        return 0.0, 0.0, 0.0, 1, s, r, vx, vy, vz
    a = (s + mu * r) / (1.0 + mu * mu)
    b = a * mu / r
    return a * nx + b * vx, a * ny + b * vy, a * nz + b * vz, 2, s, r, vx, vy, vz


@njit(cache=True, error_model="numpy", inline="always")
def _piece_scale(mu, kap, dd, di):
    """``1 / (1 + dd mu^2 + di)`` (``kap = 1 / (1 + mu^2)``: a division only when both
    the disk and the interval are active)."""
    if dd:
        return 1.0 / (2.0 + mu * mu) if di else kap
    return 0.5 if di else 1.0


@njit(cache=True, error_model="numpy", inline="always")
def _model_projection(mu, kap, c, lo, hi, soft, nx, ny, nz, zx, zy, zz, zs, jac):
    """Euclidean projection of ``(z, z_s)`` (R^3 x R) onto the contact model's set
    ``C = {(f, s) : lo' <= f_n <= hi, ||f_t|| <= mu (f_n - c), |s| <= f_n - c}``, with
    ``lo' = max(lo, c)`` (the torsion row only when ``soft``: ``s = tau / gamma``, so
    ``|tau| <= gamma (f_n - c)``, the soft-finger set moving with the cone apex;
    ``docs/design.md``, "The contact model in the dual kernel").

    For a fixed normal force ``t`` the rest separates: ``f_t`` is the projection of
    ``v = z - z_n n`` onto the disk of radius ``mu (t - c)`` and ``s`` that of ``z_s``
    onto ``[-(t - c), t - c]``, so ``t`` minimizes the convex piecewise quadratic::

        phi(t) = (t - z_n)^2/2 + max(0, r - mu (t - c))^2/2 + max(0, |z_s| + c - t)^2/2

    (``r = ||v||``) over ``[lo', hi]``: the root of ``phi'`` on one of its (at most
    three) pieces, ``t = (z_n + dd (mu r + mu^2 c) + di (|z_s| + c)) / (1 + dd mu^2 +
    di)`` with ``dd``, ``di`` the active flags of the disk and the interval, clamped.

    Generalized Jacobian (``jac``), in the basis ``n``, ``e = v / r``, ``e_p = n x e``,
    ``e_s``: ``J = a w w^T + (1 - dd) (I - n n^T) + dd rho e_p e_p^T + (1 - di) e_s e_s^T``
    with ``w = n + dd mu e + di sign(z_s) e_s``, ``a = 1 / (1 + dd mu^2 + di)`` for an
    unclamped ``t`` (0 when a bound holds it) and ``rho = mu (t - c) / r``.

    Returns ``(fx, fy, fz, s, j00, j10, j11, j20, j21, j22, jf0, jf1, jf2, jss)``: the
    projected force (object frame) and scaled torsion, the force block of J (lower
    triangle), its torsion column and torsion entry (zeros unless ``jac``).
    """
    zn, vx, vy, vz, r = _normal_split(nx, ny, nz, zx, zy, zz)
    q = abs(zs) + c
    if soft:
        # phi'(t) = t - z_n - mu max(0, r - mu (t - c)) - max(0, q - t), nondecreasing:
        # its sign at the two breakpoints tells the piece of the root
        t1 = c + r / mu  # the disk term vanishes above t1, the interval's above q
        b1 = min(t1, q)
        b2 = max(t1, q)
        d1 = b1 - zn - mu * max(0.0, r - mu * (b1 - c)) - max(0.0, q - b1)
        if d1 >= 0.0:  # below both breakpoints: both terms active
            dd = True
            di = True
        else:
            d2 = b2 - zn - mu * max(0.0, r - mu * (b2 - c)) - max(0.0, q - b2)
            dd = d2 >= 0.0 and t1 >= q
            di = d2 >= 0.0 and t1 < q
    else:
        dd = r >= mu * (zn - c)  # phi'(t1) = t1 - z_n >= 0, t1 = c + r / mu
        di = False
    t = zn
    if dd:
        t += mu * r + mu * mu * c
    if di:
        t += q
    t *= _piece_scale(mu, kap, dd, di)
    free = True
    lop = max(lo, c)
    if t < lop:
        t = lop
        free = False
    elif t > hi:
        t = hi
        free = False
    rad = mu * (t - c)
    dd = r > rad
    di = soft and q > t
    fx = t * nx
    fy = t * ny
    fz = t * nz
    rho = 1.0
    ex = ey = ez = 0.0
    if dd:
        ri = 1.0 / r
        rho = rad * ri
        ex = vx * ri
        ey = vy * ri
        ez = vz * ri
    fx += rho * vx
    fy += rho * vy
    fz += rho * vz
    sv = zs if soft else 0.0
    if di:
        sv = t - c if zs > 0.0 else c - t
    j00 = j10 = j11 = j20 = j21 = j22 = jf0 = jf1 = jf2 = jss = 0.0
    if not jac:
        return fx, fy, fz, sv, j00, j10, j11, j20, j21, j22, jf0, jf1, jf2, jss
    a = _piece_scale(mu, kap, dd, di) if free else 0.0
    gx = nx + (mu * ex if dd else 0.0)
    gy = ny + (mu * ey if dd else 0.0)
    gz = nz + (mu * ez if dd else 0.0)
    if dd:  # rho e_p e_p^T, e_p = n x e
        px = ny * ez - nz * ey
        py = nz * ex - nx * ez
        pz = nx * ey - ny * ex
        j00, j10, j11, j20, j21, j22 = _outer3(rho, px, py, pz)
    else:  # I - n n^T
        j00 = 1.0 - nx * nx
        j10 = -ny * nx
        j11 = 1.0 - ny * ny
        j20 = -nz * nx
        j21 = -nz * ny
        j22 = 1.0 - nz * nz
    j00, j10, j11, j20, j21, j22 = _add_outer3(j00, j10, j11, j20, j21, j22, a, gx, gy, gz)
    if soft:
        if di:
            sg = a if zs > 0.0 else -a
            jf0 = sg * gx
            jf1 = sg * gy
            jf2 = sg * gz
            jss = a
        else:
            jss = 1.0
    return fx, fy, fz, sv, j00, j10, j11, j20, j21, j22, jf0, jf1, jf2, jss


@njit(cache=True, error_model="numpy", inline="always")
def _ball_projection(hi, zx, zy, zz, jac):
    """Projection of ``z`` onto the ball ``||f|| <= hi`` (a bi-directional contact with a
    ceiling): ``z min(1, hi / ||z||)``; outside, ``J = (hi / ||z||) (I - e e^T)``,
    ``e = z / ||z||`` (inside ``J = I``).  Returns ``(fx, fy, fz, inside, j00, j10, j11,
    j20, j21, j22)`` (J's lower triangle, zeros when inside or not ``jac``)."""
    r = math.sqrt(zx * zx + zy * zy + zz * zz)
    j00 = j10 = j11 = j20 = j21 = j22 = 0.0
    if r <= hi:
        return zx, zy, zz, True, j00, j10, j11, j20, j21, j22
    ri = 1.0 / r
    b = hi * ri
    if jac:
        ex = zx * ri
        ey = zy * ri
        ez = zz * ri
        j00 = b * (1.0 - ex * ex)
        j10 = -b * ey * ex
        j11 = b * (1.0 - ey * ey)
        j20 = -b * ez * ex
        j21 = -b * ez * ey
        j22 = b * (1.0 - ez * ez)
    return b * zx, b * zy, b * zz, False, j00, j10, j11, j20, j21, j22


@njit(cache=True, error_model="numpy")
def model_projection(mu, c, lo, hi, gamma, n, z, zs):
    """:func:`_model_projection` for arrays (tests, reference code): the projection of
    ``(z (3,), zs)`` onto the set of a cone contact with friction ``mu``, apex shift
    ``c`` [N], normal force bounds ``lo``, ``hi`` [N] and, when ``gamma > 0``, the
    torsion variable ``s = tau / gamma`` with ``|s| <= f_n``.  Returns ``(f (3,), s,
    J (4, 4))``, J the generalized Jacobian with respect to ``(z, zs)`` (the torsion
    row and column are zero when ``gamma == 0``)."""
    kap = 1.0 / (1.0 + mu * mu)
    out = _model_projection(
        mu, kap, c, lo, hi, gamma > 0.0, n[0], n[1], n[2], z[0], z[1], z[2], zs, True
    )
    f = np.empty(3)
    f[0], f[1], f[2] = out[0], out[1], out[2]
    J = np.zeros((4, 4))
    J[0, 0], J[1, 0], J[1, 1], J[2, 0], J[2, 1], J[2, 2] = out[4:10]
    J[0, 1], J[0, 2], J[1, 2] = J[1, 0], J[2, 0], J[2, 1]
    J[3, 0], J[3, 1], J[3, 2], J[3, 3] = out[10], out[11], out[12], out[13]
    J[0, 3], J[1, 3], J[2, 3] = out[10], out[11], out[12]
    return f, out[3], J


@njit(cache=True, error_model="numpy")
def ball_projection(hi, z):
    """:func:`_ball_projection` for arrays: ``(f (3,), J (3, 3))``."""
    out = _ball_projection(hi, z[0], z[1], z[2], True)
    f = np.empty(3)
    f[0], f[1], f[2] = out[0], out[1], out[2]
    J = np.eye(3) if out[3] else np.zeros((3, 3))
    if not out[3]:
        J[0, 0], J[1, 0], J[1, 1], J[2, 0], J[2, 1], J[2, 2] = out[4:10]
        J[0, 1], J[0, 2], J[1, 2] = J[1, 0], J[2, 0], J[2, 1]
    return f, J


@njit(cache=True, error_model="numpy")
def _evaluate(model, shift, S, rq, rl, F, T, rg, rh, hess):
    """Dual value, primal forces, gradient and generalized Hessian at ``l = S[rl]``.

    Returns ``(g(l), ||F||^2, g(l) - l.Q)``; writes ``F(l)`` (m, 3), the scaled torsions
    ``s_i(l)`` of the soft contacts to ``T`` (m,) (other entries untouched),
    ``S[rg] = Q - W F(l)`` (Q = ``S[rq]``), ``S[rg + R_WOFF] = W F(l)`` and, if ``hess``,
    the lower triangle of ``H = sum_i (1/w_i) G_i J_i G_i^T`` to rows ``rh..rh+5``,
    accumulated in registers: ``W_i J W_i^T = [[J, J P^T], [P J, P J P^T]]`` with
    ``P = [p x]``; a soft contact's torsion column ``(0, gamma'' n)`` of ``G_i`` adds
    its terms to the moment blocks.  (Without ``hess`` it costs about half: the Newton
    iteration skips H where it expects the point to be the last one.)  Contacts that
    use the contact model (column ``G_EXT``) take :func:`_model_projection` or
    :func:`_ball_projection`; the others the plain cone's closed form, as before.
    """
    m = int(model[O_M])
    ow = O_GEO + GEO_COLUMNS * m
    ok = ow + m
    l0, l1, l2, l3, l4, l5 = _row6(S, rl)
    # e accumulates W F, gs the sum term of g: both independent of Q, so that a stored
    # evaluation serves another wrench (see _solve_one)
    e0 = e1 = e2 = e3 = e4 = e5 = 0.0
    gs = 0.0
    ff = 0.0
    # H blocks: top-left J (lower), bottom-left B = P J, bottom-right C = P J P^T (lower)
    h00 = h10 = h11 = h20 = h21 = h22 = 0.0
    b00 = b01 = b02 = b10 = b11 = b12 = b20 = b21 = b22 = 0.0
    c00 = c10 = c11 = c20 = c21 = c22 = 0.0
    for i in range(m):
        o = O_GEO + GEO_COLUMNS * i
        kind = model[o + 7]
        if kind == CONTACT_OFF:
            F[i, 0] = 0.0
            F[i, 1] = 0.0
            F[i, 2] = 0.0
            continue
        px, py, pz = _position(model, o)
        yx, yy, yz = _transpose_map(l0, l1, l2, l3, l4, l5, px, py, pz)
        w = model[ow + i]
        case = 0
        nx = ny = nz = mu = s = r = vx = vy = vz = ri = kap = 0.0
        j00 = j10 = j11 = j20 = j21 = j22 = 0.0
        ext = model[o + G_EXT] != 0.0
        soft = False
        kg = sv = jf0 = jf1 = jf2 = jss = 0.0
        if ext:
            # the contact model: bounded (soft) cone or bounded bi-directional contact
            bs = S[R_BS, 0]
            inside = False
            if kind == CONTACT_FREE:
                fx, fy, fz, inside, j00, j10, j11, j20, j21, j22 = _ball_projection(
                    model[o + G_HI] * bs, w * yx, w * yy, w * yz, hess
                )
            else:
                nx, ny, nz = _normal(model, o)
                kg = model[o + G_GAMMA]
                soft = kg > 0.0
                ys = kg * (nx * l3 + ny * l4 + nz * l5) if soft else 0.0
                (fx, fy, fz, sv, j00, j10, j11, j20, j21, j22, jf0, jf1, jf2, jss) = (
                    _model_projection(
                        model[o + 6],
                        model[ok + i],
                        shift * model[o + 8],
                        model[o + G_LO] * bs,
                        model[o + G_HI] * bs,
                        soft,
                        nx,
                        ny,
                        nz,
                        w * yx,
                        w * yy,
                        w * yz,
                        w * ys,
                        hess,
                    )
                )
                if soft:
                    T[i] = sv
                    gs += 0.5 * sv * sv / w - ys * sv
                    e3 += kg * sv * nx
                    e4 += kg * sv * ny
                    e5 += kg * sv * nz
            if not inside:
                case = 3
                j00 *= w
                j10 *= w
                j11 *= w
                j20 *= w
                j21 *= w
                j22 *= w
        elif kind == CONTACT_FREE:
            fx = w * yx
            fy = w * yy
            fz = w * yz
        else:
            # cone_projection(mu, n, w y - c n) + c n, written out so that the boundary
            # case costs one division (1/r; kappa = 1/(1 + mu^2) is precomputed)
            nx, ny, nz = _normal(model, o)
            mu = model[o + 6]
            c = shift * model[o + 8]
            zx = w * yx - c * nx
            zy = w * yy - c * ny
            zz = w * yz - c * nz
            s, vx, vy, vz, r = _normal_split(nx, ny, nz, zx, zy, zz)
            if r <= mu * s:
                fx = c * nx + zx
                fy = c * ny + zy
                fz = c * nz + zz
            elif mu * r <= -s:
                case = 1
                fx = c * nx
                fy = c * ny
                fz = c * nz
            else:
                case = 2
                ri = 1.0 / r
                kap = model[ok + i]
                a = (s + mu * r) * kap
                b = a * mu * ri
                fx = (c + a) * nx + b * vx
                fy = (c + a) * ny + b * vy
                fz = (c + a) * nz + b * vz
        F[i, 0] = fx
        F[i, 1] = fy
        F[i, 2] = fz
        f2 = fx * fx + fy * fy + fz * fz
        ff += f2
        gs += 0.5 * f2 / w - (yx * fx + yy * fy + yz * fz)
        e0, e1, e2, e3, e4, e5 = add_contact_wrench(e0, e1, e2, e3, e4, e5, px, py, pz, fx, fy, fz)
        if not hess:
            continue
        if case == 0:
            # J = w I: B = w P, C = w (|p|^2 I - p p^T)
            h00 += w
            h11 += w
            h22 += w
            b01 -= w * pz
            b02 += w * py
            b10 += w * pz
            b12 -= w * px
            b20 -= w * py
            b21 += w * px
            pp = px * px + py * py + pz * pz
            c00 += w * (pp - px * px)
            c10 -= w * py * px
            c11 += w * (pp - py * py)
            c20 -= w * pz * px
            c21 -= w * pz * py
            c22 += w * (pp - pz * pz)
        elif case >= 2:
            if case == 2:
                tx = vx * ri
                ty = vy * ri
                tz = vz * ri
                al = w * kap
                be = al * mu * (s + mu * r) * ri
                ux = nx + mu * tx
                uy = ny + mu * ty
                uz = nz + mu * tz
                ex = ny * tz - nz * ty
                ey = nz * tx - nx * tz
                ez = nx * ty - ny * tx
                # J = al u u^T + be e e^T
                j00, j10, j11, j20, j21, j22 = _outer3(al, ux, uy, uz)
                j00, j10, j11, j20, j21, j22 = _add_outer3(
                    j00, j10, j11, j20, j21, j22, be, ex, ey, ez
                )
            h00, h10, h11, h20, h21, h22 = _add_lower3(
                h00, h10, h11, h20, h21, h22, j00, j10, j11, j20, j21, j22
            )
            # B = P J, rows of P: (0, -pz, py), (pz, 0, -px), (-py, px, 0)
            q00 = -pz * j10 + py * j20
            q01 = -pz * j11 + py * j21
            q02 = -pz * j21 + py * j22
            q10 = pz * j00 - px * j20
            q11 = pz * j10 - px * j21
            q12 = pz * j20 - px * j22
            q20 = -py * j00 + px * j10
            q21 = -py * j10 + px * j11
            q22 = -py * j20 + px * j21
            b00 += q00
            b01 += q01
            b02 += q02
            b10 += q10
            b11 += q11
            b12 += q12
            b20 += q20
            b21 += q21
            b22 += q22
            # C = B P^T: C[a][0] = -pz B[a][1] + py B[a][2], C[a][1] = pz B[a][0] - px B[a][2],
            # C[a][2] = -py B[a][0] + px B[a][1]
            c00 += -pz * q01 + py * q02
            c10 += -pz * q11 + py * q12
            c11 += pz * q10 - px * q12
            c20 += -pz * q21 + py * q22
            c21 += pz * q20 - px * q22
            c22 += -py * q20 + px * q21
            if soft:
                # the torsion column (0, k n) of G_i: B += k n jf^T, C += k (n (p x jf)^T +
                # (p x jf) n^T) + k^2 jss n n^T, with jf, jss J's torsion column and entry
                jf0 *= w
                jf1 *= w
                jf2 *= w
                ks = kg * kg * w * jss
                b00 += kg * nx * jf0
                b01 += kg * nx * jf1
                b02 += kg * nx * jf2
                b10 += kg * ny * jf0
                b11 += kg * ny * jf1
                b12 += kg * ny * jf2
                b20 += kg * nz * jf0
                b21 += kg * nz * jf1
                b22 += kg * nz * jf2
                cx = py * jf2 - pz * jf1
                cy = pz * jf0 - px * jf2
                cz = px * jf1 - py * jf0
                c00 += kg * 2.0 * nx * cx + ks * nx * nx
                c10 += kg * (ny * cx + cy * nx) + ks * ny * nx
                c11 += kg * 2.0 * ny * cy + ks * ny * ny
                c20 += kg * (nz * cx + cz * nx) + ks * nz * nx
                c21 += kg * (nz * cy + cz * ny) + ks * nz * ny
                c22 += kg * 2.0 * nz * cz + ks * nz * nz
    rw = rg + R_WOFF
    S[rw, 0] = e0
    S[rw, 1] = e1
    S[rw, 2] = e2
    S[rw, 3] = e3
    S[rw, 4] = e4
    S[rw, 5] = e5
    g = _dot6(S, rl, rq) + gs
    for k in range(6):
        S[rg, k] = S[rq, k] - S[rw, k]
    if not hess:
        return g, ff, gs
    S[rh, 0] = h00
    S[rh + 1, 0] = h10
    S[rh + 1, 1] = h11
    S[rh + 2, 0] = h20
    S[rh + 2, 1] = h21
    S[rh + 2, 2] = h22
    S[rh + 3, 0] = b00
    S[rh + 3, 1] = b01
    S[rh + 3, 2] = b02
    S[rh + 4, 0] = b10
    S[rh + 4, 1] = b11
    S[rh + 4, 2] = b12
    S[rh + 5, 0] = b20
    S[rh + 5, 1] = b21
    S[rh + 5, 2] = b22
    S[rh + 3, 3] = c00
    S[rh + 4, 3] = c10
    S[rh + 4, 4] = c11
    S[rh + 5, 3] = c20
    S[rh + 5, 4] = c21
    S[rh + 5, 5] = c22
    return g, ff, gs


@njit(cache=True, error_model="numpy")
def _factor(S, rh, rho):
    """``L D L^T`` factor of ``H + rho I``, H the lower triangle at ``rh``: rows ``R_A``
    hold the unit lower triangle L below the diagonal and D on it.

    Square-root free (a Cholesky factor would put six square roots and six divisions
    on the critical path; this has six divisions).  Column j: ``w_k = L_jk d_k``,
    ``d_j = a_jj - sum_k L_jk w_k``, ``L_ij = (a_ij - sum_k L_ik w_k) (1 / d_j)`` (k < j,
    summed in order), written out on scalars so that the 21 entries stay in registers;
    ``tests/core/test_dual_kernel.py`` holds the loop form it equals bit for bit.
    Returns False when a pivot is not positive (H + rho I not numerically positive
    definite; the caller raises ``rho``).
    """
    h = S[rh]
    a00 = h[0] + rho
    h = S[rh + 1]
    a10, a11 = h[0], h[1] + rho
    h = S[rh + 2]
    a20, a21, a22 = h[0], h[1], h[2] + rho
    h = S[rh + 3]
    a30, a31, a32, a33 = h[0], h[1], h[2], h[3] + rho
    h = S[rh + 4]
    a40, a41, a42, a43, a44 = h[0], h[1], h[2], h[3], h[4] + rho
    h = S[rh + 5]
    a50, a51, a52, a53, a54, a55 = h[0], h[1], h[2], h[3], h[4], h[5] + rho
    d0 = a00
    if not d0 > 0.0:
        return False
    r = 1.0 / d0
    l10 = a10 * r
    l20 = a20 * r
    l30 = a30 * r
    l40 = a40 * r
    l50 = a50 * r
    w0 = l10 * d0
    d1 = a11 - l10 * w0
    if not d1 > 0.0:
        return False
    r = 1.0 / d1
    l21 = (a21 - l20 * w0) * r
    l31 = (a31 - l30 * w0) * r
    l41 = (a41 - l40 * w0) * r
    l51 = (a51 - l50 * w0) * r
    w0, w1 = l20 * d0, l21 * d1
    d2 = a22 - l20 * w0 - l21 * w1
    if not d2 > 0.0:
        return False
    r = 1.0 / d2
    l32 = (a32 - l30 * w0 - l31 * w1) * r
    l42 = (a42 - l40 * w0 - l41 * w1) * r
    l52 = (a52 - l50 * w0 - l51 * w1) * r
    w0, w1, w2 = l30 * d0, l31 * d1, l32 * d2
    d3 = a33 - l30 * w0 - l31 * w1 - l32 * w2
    if not d3 > 0.0:
        return False
    r = 1.0 / d3
    l43 = (a43 - l40 * w0 - l41 * w1 - l42 * w2) * r
    l53 = (a53 - l50 * w0 - l51 * w1 - l52 * w2) * r
    w0, w1, w2, w3 = l40 * d0, l41 * d1, l42 * d2, l43 * d3
    d4 = a44 - l40 * w0 - l41 * w1 - l42 * w2 - l43 * w3
    if not d4 > 0.0:
        return False
    r = 1.0 / d4
    l54 = (a54 - l50 * w0 - l51 * w1 - l52 * w2 - l53 * w3) * r
    w0, w1, w2, w3, w4 = l50 * d0, l51 * d1, l52 * d2, l53 * d3, l54 * d4
    d5 = a55 - l50 * w0 - l51 * w1 - l52 * w2 - l53 * w3 - l54 * w4
    if not d5 > 0.0:
        return False
    f = S[R_A]
    f[0] = d0
    f = S[R_A + 1]
    f[0], f[1] = l10, d1
    f = S[R_A + 2]
    f[0], f[1], f[2] = l20, l21, d2
    f = S[R_A + 3]
    f[0], f[1], f[2], f[3] = l30, l31, l32, d3
    f = S[R_A + 4]
    f[0], f[1], f[2], f[3], f[4] = l40, l41, l42, l43, d4
    f = S[R_A + 5]
    f[0], f[1], f[2], f[3], f[4], f[5] = l50, l51, l52, l53, l54, d5
    return True


@njit(cache=True, error_model="numpy")
def _solve_factored(S, rb, rx):
    """``S[rx] = (L D L^T)^-1 S[rb]`` with the factor of :func:`_factor` (``rx != rb``):
    forward substitution with L, division by D, back substitution with L^T, on scalars
    (the loop form: ``tests/core/test_dual_kernel.py``)."""
    f = S[R_A + 1]
    l10 = f[0]
    f = S[R_A + 2]
    l20, l21 = f[0], f[1]
    f = S[R_A + 3]
    l30, l31, l32 = f[0], f[1], f[2]
    f = S[R_A + 4]
    l40, l41, l42, l43 = f[0], f[1], f[2], f[3]
    f = S[R_A + 5]
    l50, l51, l52, l53, l54 = f[0], f[1], f[2], f[3], f[4]
    b = S[rb]
    y0 = b[0]
    y1 = b[1] - l10 * y0
    y2 = b[2] - l20 * y0 - l21 * y1
    y3 = b[3] - l30 * y0 - l31 * y1 - l32 * y2
    y4 = b[4] - l40 * y0 - l41 * y1 - l42 * y2 - l43 * y3
    y5 = b[5] - l50 * y0 - l51 * y1 - l52 * y2 - l53 * y3 - l54 * y4
    x0 = y0 / S[R_A, 0]
    x1 = y1 / S[R_A + 1, 1]
    x2 = y2 / S[R_A + 2, 2]
    x3 = y3 / S[R_A + 3, 3]
    x4 = y4 / S[R_A + 4, 4]
    x5 = y5 / S[R_A + 5, 5]
    x4 = x4 - l54 * x5
    x3 = x3 - l43 * x4 - l53 * x5
    x2 = x2 - l32 * x3 - l42 * x4 - l52 * x5
    x1 = x1 - l21 * x2 - l31 * x3 - l41 * x4 - l51 * x5
    x0 = x0 - l10 * x1 - l20 * x2 - l30 * x3 - l40 * x4 - l50 * x5
    x = S[rx]
    x[0], x[1], x[2], x[3], x[4], x[5] = x0, x1, x2, x3, x4, x5


@njit(cache=True, error_model="numpy")
def _remove_null(model, S, r):
    """``S[r] <- S[r] - N N^T S[r]``: drop the part that no contact force can produce."""
    for a in range(6):
        t = 0.0
        for b in range(6):
            t += model[O_PNULL + 6 * a + b] * S[r, b]
        S[R_TMP, a] = t
    for a in range(6):
        S[r, a] -= S[R_TMP, a]


@njit(cache=True, error_model="numpy")
def _certificate_quality(model, shift, bs, S, rq, rd, fscale):
    """``(gamma, v)`` of the candidate ``d = S[rd]`` for ``Q = S[rq]``, the model's force
    bounds scaled by ``bs``.

    See :func:`certificate_quality`.  ``fscale > 0``: only the test of
    :func:`_is_certificate` matters, ``v fscale <= cert_tol gamma``; where gamma cannot
    change (no cone shift, no contact model) the sum stops at the first contact that
    fails it, and the ``v`` returned is then only a lower bound (``inf`` for ``gamma <=
    0``; see docs/design.md, "Certificate tests that stop early")."""
    m = int(model[O_M])
    d0, d1, d2, d3, d4, d5 = _row6(S, rd)
    gamma = _dot6(S, rq, rd)
    v2 = 0.0
    early = fscale > 0.0 and shift == 0.0 and model[O_EXT] == 0.0
    if early and not gamma > 0.0:
        return gamma, math.inf
    allowed = model[O_CERT_TOL] * gamma
    for i in range(m):
        if early and math.sqrt(v2) * fscale > allowed:
            break
        o = O_GEO + GEO_COLUMNS * i
        kind = model[o + 7]
        if kind == CONTACT_OFF:
            continue
        px, py, pz = _position(model, o)
        yx, yy, yz = _transpose_map(d0, d1, d2, d3, d4, d5, px, py, pz)
        if model[o + G_EXT] != 0.0:
            gamma -= _model_support(model, o, shift * model[o + 8], bs, d3, d4, d5, yx, yy, yz)
            v2 += _model_support_violation(model, o, d3, d4, d5, yx, yy, yz)
            continue
        if kind == CONTACT_FREE:
            v2 += yx * yx + yy * yy + yz * yz
            continue
        hx, hy, hz, case, s, r, vx, vy, vz = cone_projection(
            model[o + 6], model[o + 3], model[o + 4], model[o + 5], yx, yy, yz
        )
        v2 += hx * hx + hy * hy + hz * hz
        gamma -= shift * model[o + 8] * s
    return gamma, math.sqrt(v2)


@njit(cache=True, error_model="numpy", inline="always")
def _recession_split(model, o, d3, d4, d5, yx, yy, yz):
    """Moreau split of a contact's ``(y, y_s) = G_i^T d`` against the recession cone R of
    its set: ``(h, h_s) = Pi_R(y, y_s)`` (R = ``{|s|, ||f_t|| / mu <= f_n}``, or the cone
    without torsion; ``{0}`` with a ceiling, then ``h = 0``).  Returns ``(y_s, hx, hy,
    hz, h_s)``."""
    nx, ny, nz = _normal(model, o)
    kg = model[o + G_GAMMA]
    soft = kg > 0.0
    ys = kg * (nx * d3 + ny * d4 + nz * d5) if soft else 0.0
    if model[o + G_HI] < math.inf:
        return ys, 0.0, 0.0, 0.0, 0.0
    mu = model[o + 6]
    h = _model_projection(
        mu, 1.0 / (1.0 + mu * mu), 0.0, 0.0, math.inf, soft, nx, ny, nz, yx, yy, yz, ys, False
    )
    return ys, h[0], h[1], h[2], h[3]


@njit(cache=True, error_model="numpy", inline="always")
def _model_support(model, o, c, bs, d3, d4, d5, yx, yy, yz):
    """The support term of a contact that uses the model (see :func:`certificate_quality`):
    ``sigma_C(pi) + c n.h`` with ``(h, h_s)`` the part of ``G_i^T d`` in the recession
    cone of ``C`` (:func:`_recession_split`), ``pi`` the rest and ``c n`` the apex.

    Bi-directional contact with ceiling ``hi``: ``sigma = hi ||y||``.  Cone contact:
    ``sigma_C(pi) = max(kappa lo', kappa hi) - c (mu ||pi_t|| + |pi_s|)`` with
    ``kappa = pi_n + mu ||pi_t|| + |pi_s|`` (the largest ``pi.x`` over ``C`` is reached
    at ``f_n = lo'`` or ``hi``, with ``f_t`` and ``s`` on their limits); without a
    ceiling ``kappa <= 0`` (pi is in the polar of R), so only ``lo'`` counts.  Bounds
    scaled by ``bs``."""
    if model[o + 7] == CONTACT_FREE:
        return model[o + G_HI] * bs * math.sqrt(yx * yx + yy * yy + yz * yz)
    ys, hx, hy, hz, hs = _recession_split(model, o, d3, d4, d5, yx, yy, yz)
    nx, ny, nz = _normal(model, o)
    mu = model[o + 6]
    qx = yx - hx
    qy = yy - hy
    qz = yz - hz
    qn, _, _, _, qt = _normal_split(nx, ny, nz, qx, qy, qz)
    k = mu * qt + abs(ys - hs)
    kappa = qn + k
    lop = max(model[o + G_LO] * bs, c)
    hi = model[o + G_HI] * bs
    top = kappa * lop
    if hi < math.inf:
        top = max(top, kappa * hi)
    return top - c * k + c * (nx * hx + ny * hy + nz * hz)


@njit(cache=True, error_model="numpy", inline="always")
def _model_support_violation(model, o, d3, d4, d5, yx, yy, yz):
    """``||(h, h_s)||^2`` of :func:`_recession_split` (0 for a bounded contact): the part
    of ``G_i^T d`` the support function cannot bound (a bi-directional contact with a
    ceiling is bounded)."""
    if model[o + 7] == CONTACT_FREE:
        return 0.0
    _, hx, hy, hz, hs = _recession_split(model, o, d3, d4, d5, yx, yy, yz)
    return hx * hx + hy * hy + hz * hz + hs * hs


@njit(cache=True, error_model="numpy")
def certificate_quality(model, shift, Q, d):
    """How well ``d`` (6,) proves that no admissible forces produce ``Q`` (6,), both in
    the object frame (evaluated in the grasp's frame of ``model``, see
    :func:`frame_wrench` and :func:`dual_to_frame`: ``gamma`` and ``y_i`` are the same
    numbers there, computed without the cancellation of far-away moments).

    Returns ``(gamma, v)``: ``gamma = d.Q - sum_i c_i n_i.y_i`` with ``y_i = W_i^T d``,
    ``c_i = shift s_i``, and ``v = sqrt(sum_i dist(y_i, polar(C_i))^2)``, the distance
    being ``||Pi_K(y_i)||`` for a cone contact, ``||y_i||`` for a bi-directional one and
    0 for a disengaged one.  For every admissible F,
    ``d.Q = sum_i y_i.f_i <= sum_i c_i n_i.y_i + v ||F - C||`` (C the apex forces), so
    ``gamma > 0`` proves ``||F - C|| >= gamma / v`` for every admissible F (and that no
    admissible F exists when ``v = 0``: an exact Farkas certificate).

    A contact that uses the contact model (bounds, torsion: ``G_i^T d = (y_i, y_s,i)``
    with ``y_s = gamma n.d_m``) contributes its support term instead
    (:func:`_model_support`): with ``(h_i, h_s,i)`` the part of ``G_i^T d`` in the
    recession cone of ``C_i`` and ``pi_i`` the rest, ``y_i.x <= sigma_Ci(pi_i) +
    c_i n_i.h_i + ||h_i|| ||x - x0_i||`` for every ``x`` in ``C_i`` (``x0_i = (c_i n_i,
    0)``), so ``gamma = d.Q - sum_i (sigma_Ci(pi_i) + c_i n_i.h_i)`` and ``v`` sums
    ``||h_i||^2``.  With a ceiling ``C_i`` is bounded: ``h_i = 0`` and ``sigma_Ci`` is
    the exact support function.  A plain contact's term is the special case.
    """
    return _certificate_quality(model, shift, 1.0, _in_grasp_frame(model, Q, d), 0, 1, 0.0)


@njit(cache=True, error_model="numpy")
def _in_grasp_frame(model, Q, d):
    """``Q''`` and ``d''`` (rows 0 and 1 of a (2, 6) array): a wrench ``Q`` and a
    multiplier or certificate ``d`` (6,) of the object frame in ``model``'s grasp frame
    (:func:`frame_wrench`, :func:`dual_to_frame`)."""
    S = np.empty((2, 6))
    c = model[O_CX : O_CX + 3]
    S[0, 0], S[0, 1], S[0, 2], S[0, 3], S[0, 4], S[0, 5], _ = frame_wrench(
        c[0], c[1], c[2], model[O_LINV], Q[0], Q[1], Q[2], Q[3], Q[4], Q[5]
    )
    dn = dual_to_frame(c, model[O_L], d)
    for k in range(6):
        S[1, k] = dn[k]
    return S


@njit(cache=True, error_model="numpy")
def _norm(q):
    """``||q||`` (6,) without overflow or underflow of the squares (scaled by the largest
    ``|q_k|``): the force scale's norm, one rounding or two from the exact value."""
    s = 0.0
    for k in range(6):
        s = max(s, abs(q[k]))
    if not (0.0 < s < math.inf):
        return s
    t = 0.0
    for k in range(6):
        t += (q[k] / s) * (q[k] / s)
    return s * math.sqrt(t)


@njit(cache=True, error_model="numpy")
def certificate_verdict(model, shift, Q, d):
    """The exact solver's acceptance of ``d`` (6,) as a proof that no admissible forces
    produce ``Q`` (6,), both in the object frame, with cone shift ``shift`` [N]:
    ``(valid, gamma, v)``, ``(gamma, v)`` of :func:`certificate_quality` and ``valid =
    gamma > 0 and max(v - r, 0) fscale <= cert_tol gamma``, where ``r = sqrt(3 m) eps
    |d_f|_inf`` is the rounding of ``d``'s force part in the object frame and ``fscale =
    max(||Q''||, shift sqrt(n_cone), ||lo||, 1e-300)`` the kernel's force scale
    (``Q''`` in the grasp's frame, ``n_cone`` cone contacts, ``lo`` their minimum normal
    forces).  The one test of the single path and of ``solve_many``'s loop."""
    S = _in_grasp_frame(model, Q, d)
    gamma, v = _certificate_quality(model, shift, 1.0, S, 0, 1, 0.0)
    fscale = max(max(_norm(S[0]), shift * math.sqrt(model[O_NCONE])), max(model[O_LONORM], 1e-300))
    rep = math.sqrt(3.0 * model[O_M]) * EPS * max(abs(d[0]), max(abs(d[1]), abs(d[2])))
    valid = gamma > 0.0 and max(v - rep, 0.0) * fscale <= model[O_CERT_TOL] * gamma
    return valid, gamma, v


@njit(cache=True, error_model="numpy")
def _is_certificate(model, shift, S, rd, fscale):
    """Accept ``d = S[rd]`` when ``gamma > 0`` and ``v fscale <= cert_tol gamma``.

    On success writes ``d / ||d||`` to ``S[R_CERT]``.
    """
    gamma, v = _certificate_quality(model, shift, S[R_BS, 0], S, R_Q, rd, fscale)
    if gamma > 0.0 and v * fscale <= model[O_CERT_TOL] * gamma:
        dn = _norm6(S, rd)
        if dn > 0.0:
            for k in range(6):
                S[R_CERT, k] = S[rd, k] / dn
            return True
    return False


@njit(cache=True, error_model="numpy")
def _final_check(model, S, F, T, margins, qbound):
    """The criteria of :func:`flrs_core.result.certify`; returns ``(valid, residual)``.

    In the grasp's frame (``Q = S[R_Q]`` and the model's positions are there):
    ``||W F - Q|| + bound <= wrench_rtol scale`` and every margin ``>= -cone_atol
    scale``, with ``scale = max(||F||, ||Q||)``, recomputed from ``F`` alone (one pass);
    ``bound`` is the rounding bound of :func:`flrs_core.result.residual_rounding_bound`
    plus ``qbound``, that of Q's transformation (:func:`frame_wrench`).  Writes the
    friction margins ``mu n.f - ||f - (n.f) n||`` [N] (``inf`` for bi-directional
    contacts, engaged or not, as :func:`flrs_core.result.friction_margin`).  Disengaged
    contacts carry exactly zero force here.  Engaged contacts that use the contact model
    are also held to their bounds to the same standard: ``lo - cone_atol scale <= f_n
    <= hi + cone_atol scale`` (cone contacts; the scaled bounds ``lo / sigma``, ``hi /
    sigma`` with ``1 / sigma = S[R_BS, 0]``), ``||f|| <= hi + cone_atol scale``
    (bi-directional) and ``|s_i| <= f_n + cone_atol scale`` for the scaled torsions
    ``T`` (m,) of soft contacts (``|tau_i| <= gamma_i f_n`` in force units); their
    moments ``gamma''_i s_i n_i`` count in the residual and ``||(F, gamma'' s)||`` is
    the force norm of the scale, as :func:`flrs_core.result.certify` measures them, and
    the margins are :func:`flrs_core.result.friction_margin`'s (the smallest slack).
    """
    m = int(model[O_M])
    obd = O_GEO + (GEO_COLUMNS + 2) * m
    e0, e1, e2, e3, e4, e5 = _row6(S, R_Q)
    ff = 0.0
    worst = math.inf  # smallest margin
    for i in range(m):
        o = O_GEO + GEO_COLUMNS * i
        px, py, pz = _position(model, o)
        fx = F[i, 0]
        fy = F[i, 1]
        fz = F[i, 2]
        e0, e1, e2, e3, e4, e5 = sub_contact_wrench(e0, e1, e2, e3, e4, e5, px, py, pz, fx, fy, fz)
        ff += fx * fx + fy * fy + fz * fz
        ext = model[o + G_EXT] != 0.0 and model[o + 7] != CONTACT_OFF
        kg = 0.0
        if ext:
            kg = model[o + G_GAMMA]
            if kg > 0.0:  # the soft finger's moment tau'' n = gamma'' s n
                tq = kg * T[i]
                e3 -= tq * model[o + 3]
                e4 -= tq * model[o + 4]
                e5 -= tq * model[o + 5]
                ff += tq * tq
        if model[obd + i] != 0.0 or model[o + 7] == CONTACT_FREE:
            margins[i] = math.inf  # bi-directional, engaged or not: no cone (A.3)
            if ext:  # the ceiling on the force's magnitude
                mg = model[o + G_HI] * S[R_BS, 0] - math.sqrt(fx * fx + fy * fy + fz * fz)
                margins[i] = mg
                if worst == worst and not mg >= worst:
                    worst = mg
            continue
        nx, ny, nz = _normal(model, o)
        fn, _, _, _, ft = _normal_split(nx, ny, nz, fx, fy, fz)
        mg = model[o + 6] * fn - ft
        if ext:  # the bounds and the torsion limit, each a slack in N
            bs = S[R_BS, 0]
            if model[o + G_LO] > 0.0:
                mg = min(mg, fn - model[o + G_LO] * bs)
            mg = min(mg, model[o + G_HI] * bs - fn)
            if kg > 0.0:
                mg = min(mg, fn - abs(T[i]))
            if not (fn == fn and T[i] == T[i]):
                mg = math.nan
        margins[i] = mg
        if worst == worst and not mg >= worst:  # a NaN margin stays the worst
            worst = mg
    res = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3 + e4 * e4 + e5 * e5)
    scale = max(math.sqrt(ff), _norm6(S, R_Q), 2.2250738585072014e-308)
    tol = model[O_WRENCH_RTOL] * scale
    # The rounding bound, a priori: every contact that carries force is engaged, and
    # engaged contacts lie within 2 L of the centre (|q_i| < 2), so the bound below is at
    # most (2m + 4) eps (sqrt 6 ||Q|| + 5 sqrt(3m) ||F||) - about 1e-13 of the scale.
    # Only a residual that close to the threshold pays for the exact bound (a second pass).
    bound = (2 * m + 4) * EPS * (2.45 + 8.67 * math.sqrt(m)) * scale
    if not res + bound + qbound <= tol or model[O_EXT] > 0.0:
        bound = (
            abs(S[R_Q, 0])
            + abs(S[R_Q, 1])
            + abs(S[R_Q, 2])
            + abs(S[R_Q, 3])
            + abs(S[R_Q, 4])
            + abs(S[R_Q, 5])
        )
        for i in range(m):
            o = O_GEO + GEO_COLUMNS * i
            pm = max(abs(model[o]), max(abs(model[o + 1]), abs(model[o + 2])))
            bound += (abs(F[i, 0]) + abs(F[i, 1]) + abs(F[i, 2])) * (1.0 + 2.0 * pm)
            if model[o + G_EXT] != 0.0 and model[o + G_GAMMA] > 0.0:
                bound += 2.0 * abs(model[o + G_GAMMA] * T[i])
        bound = (2 * m + 4) * EPS * bound
    bound += qbound
    valid = math.isfinite(scale) and res + bound <= tol and (worst >= -model[O_CONE_ATOL] * scale)
    return valid, res


@njit(cache=True, error_model="numpy")
def _maximize(model, shift, S, F, T, rho_t, plain, max_it, tol, qn, fscale0, reuse):
    """Semismooth Newton ascent on ``phi(l) = g(l) - rho_t/2 ||l||^2`` from ``l = S[R_L]``.

    ``plain`` (``rho_t = 0``): Levenberg-regularized Newton on g itself.  Otherwise one
    stage of the Tikhonov continuation, ending when ``||grad phi|| <= STAGE_TOL``
    (relative).  While the residual stalls, ``Q - W F``, ``(H + rho I)^-1 l`` and the
    Newton step are tried as infeasibility certificates.  Returns ``(code, iterations)``;
    ``CODE_NOT_CONVERGED``: budget or stage ended without an answer.  ``F`` belongs to
    the final ``l``.

    Convergence: ``||grad g|| <= tol fscale``, or ``||grad g|| <= ROUNDING_FLOOR eps hs
    ||l||`` together with the certify residual ``||grad g|| <= wrench_rtol fscale``.  The
    floor is the rounding floor of the computed gradient: a change of ``l`` by its
    rounding ``eps ||l||`` moves ``grad g = Q - W F(l)`` by up to ``||H|| eps ||l||``
    (``||H|| <= trace H = 6 hs``), so no iteration can resolve it better.  It only
    matters for near-degenerate grasps whose optimum needs a huge dual (forces 10^3 to
    10^4 times the wrench).  On those the gradient's rounding (of ``W^T l`` and of the
    projections) can stall it above that floor, so plain Newton also converges when
    ``||grad g||`` is within the certify residual and within ``FLOOR_STALL eps hs ||l||``
    and has reached no new minimum for ``FLOOR_PATIENCE`` iterations.  The kernel's
    :func:`_final_check` (the certify criteria) still decides whether the answer is
    CONVERGED.

    The first step, if longer than ``STEP_BOUND max(||l||, fscale)``, is shortened to that
    length before the line search (an ascent direction still).

    ``reuse``: ``l`` is the final point of the previous solve (:func:`_solve_one`), whose
    evaluation is still in ``S``: ``W F(l)`` and the sum term of g are exact (they do not
    depend on Q), and the Hessian of its last full evaluation (a nearby iterate) serves
    for the first step; ``F(l)`` is written again only if no step is taken.

    Returns ``(code, iterations, ||grad g||)`` (the gradient norm at the final ``l``).  On
    convergence of the plain iteration, row ``R_C1`` / ``R_C2`` receive the sum term of
    g, ``||F||^2`` and the rows of the final gradient and of the last Hessian.
    """
    rank_deficient = model[O_RANKDEF] != 0.0
    hs = model[O_HS]
    if reuse:
        rg = int(S[R_C1, 5])
        rh = int(S[R_C2, 0])
        gs = S[R_C1, 3]
        ff = S[R_C1, 4]
        rw = rg + R_WOFF
        for k in range(6):
            S[rg, k] = S[R_QR, k] - S[rw, k]
        g = _dot6(S, R_L, R_QR) + gs  # as _evaluate computes it
    else:
        rg = R_G1
        rh = R_H1
        g, ff, gs = _evaluate(model, shift, S, R_QR, R_L, F, T, rg, rh, True)
    rgt = R_G1 + R_G2 - rg
    rht = R_H1 + R_H2 - rh
    have_h = True  # S[rh] holds H at l (or, reusing, at a nearby point)
    stale = reuse  # F not yet written for l
    it = 0
    gn_prev = math.inf
    gn_best = math.inf
    it_best = 0
    rho_a = 0.0
    while True:
        phi = g
        pn2 = 0.0
        for k in range(6):
            lk = S[R_L, k]
            e = S[rg, k] - rho_t * lk
            S[R_GPHI, k] = e
            pn2 += e * e
            phi -= 0.5 * rho_t * lk * lk
        pn = math.sqrt(pn2)
        gn = _norm6(S, rg)
        fscale = max(qn, math.sqrt(ff), 1e-300)
        code = -1
        stalled = gn > STALL_RATIO * gn_prev
        if gn < gn_best:
            gn_best = gn
            it_best = it
        if not (math.isfinite(gn) and math.isfinite(phi)):
            code = CODE_FAILED
        elif gn <= tol * fscale or (
            gn <= model[O_WRENCH_RTOL] * fscale
            and (
                gn <= ROUNDING_FLOOR * EPS * hs * _norm6(S, R_L)
                or (
                    plain
                    and it - it_best >= FLOOR_PATIENCE
                    and gn <= FLOOR_STALL * EPS * hs * _norm6(S, R_L)
                )
            )
        ):
            code = CODE_CONVERGED
            if plain:
                S[R_C1, 0] = -1.0  # written by this solve; _solve_one validates it
                S[R_C1, 3] = gs
                S[R_C1, 4] = ff
                S[R_C1, 5] = rg
                S[R_C2, 0] = rh
        elif stalled and it > 0 and _is_certificate(model, shift, S, rg, fscale0):
            code = CODE_INFEASIBLE
        elif (not plain and pn <= STAGE_TOL * fscale) or it >= max_it:
            code = CODE_NOT_CONVERGED
        if code >= 0:
            if stale:
                _evaluate(model, shift, S, R_QR, R_L, F, T, rg, rht, False)
            return code, it, gn
        gn_prev = gn
        it += 1
        if not have_h:
            _evaluate(model, shift, S, R_QR, R_L, F, T, rg, rh, True)
        if plain:
            rho = hs * max(LM_MIN, min(LM_MAX, LM_COEF * gn / fscale)) + rho_a
        else:
            rho = rho_t + hs * LM_MIN + rho_a
        # Near the optimum (quadratic convergence) the trial point is expected to be the
        # last one: evaluate it without H, which is computed above only if it was not.
        hess_t = not plain or gn > GRAD_ONLY * fscale
        while not _factor(S, rh, rho):
            rho *= 100.0
        _solve_factored(S, R_GPHI, R_DL)
        if rank_deficient:
            _remove_null(model, S, R_DL)
        # Infeasibility candidates.  (H + rho I)^-1 l keeps the part of l that moves no
        # active contact force: for l = r*/rho_T + a + O(rho_T) it is the first-order
        # extrapolation of rho_T l to rho_T -> 0.  The Newton step is the same filter
        # applied to the residual.
        if stalled and it > 1:
            _solve_factored(S, R_L, R_LTRY)
            if rank_deficient:
                _remove_null(model, S, R_LTRY)
            if _is_certificate(model, shift, S, R_LTRY, fscale0):
                return CODE_INFEASIBLE, it, gn
            if _is_certificate(model, shift, S, R_DL, fscale0):
                return CODE_INFEASIBLE, it, gn
        # The first step from a start is bounded (design.md, "A bound on the first Newton
        # step"): where H is singular along a direction in which g is curved (a contact
        # in its polar cone about to carry force) it is about ||grad|| / rho long.
        if it == 1:  # (squared lengths: no square root unless the bound applies)
            dn2 = _dot6(S, R_DL, R_DL)
            ln2 = max(_dot6(S, R_L, R_L), fscale * fscale)
            if dn2 > STEP_BOUND * STEP_BOUND * ln2:
                c = STEP_BOUND * math.sqrt(ln2) / math.sqrt(dn2)
                for k in range(6):
                    S[R_DL, k] *= c
        slope = _dot6(S, R_GPHI, R_DL)
        # Armijo line search on phi (concave).  A rejected step t is shortened to the
        # secant zero of phi'(t) = grad phi(l + t dl).dl between 0 and t, safeguarded
        # to [0.01 t, 0.9 t].  Where phi's change is below rounding, a decrease of
        # ||grad phi|| is accepted instead.
        t = 1.0
        accepted = False
        gt = 0.0
        fft = 0.0
        gst = 0.0
        for _ in range(40):
            for k in range(6):
                S[R_LTRY, k] = S[R_L, k] + t * S[R_DL, k]
            gt, fft, gst = _evaluate(model, shift, S, R_QR, R_LTRY, F, T, rgt, rht, hess_t)
            phit = gt
            dphi = 0.0
            s2 = 0.0
            for k in range(6):
                lk = S[R_LTRY, k]
                phit -= 0.5 * rho_t * lk * lk
                e = S[rgt, k] - rho_t * lk
                dphi += e * S[R_DL, k]
                s2 += e * e
            if phit >= phi + 1e-4 * t * slope:
                accepted = True
            elif abs(phit - phi) <= 1e-13 * (abs(phi) + 1e-300):
                accepted = math.sqrt(s2) < pn
            if accepted:
                break
            if dphi < 0.0:
                t = min(max(t * slope / (slope - dphi), 0.01 * t), 0.9 * t)
            else:
                t *= 0.5
        if not accepted:
            _evaluate(model, shift, S, R_QR, R_L, F, T, rg, rht, False)
            return CODE_NOT_CONVERGED, it, gn
        # Adaptive Levenberg term: a short step means that H (the curvature of the
        # current piece) underestimates the curvature along dl, typically where a
        # contact in its polar cone (J = 0) becomes active; the next rho ~ rho / t
        # shortens the step where H is flat.  Full steps relax it again.
        if t < 0.5:
            rho_a = rho / t
        elif t == 1.0:
            rho_a *= 0.1
        for k in range(6):
            S[R_L, k] = S[R_LTRY, k]
        rg, rgt = rgt, rg
        if hess_t:  # rh keeps the last Hessian computed
            rh, rht = rht, rh
        have_h = hess_t
        stale = False
        g = gt
        ff = fft
        gs = gst


@njit(cache=True, error_model="numpy")
def _solve_one(model, shift, warm, max_iter, tol, F, T, margins, dual, S, reuse_ok):
    """One exact solve of ``Q = S[R_Q]``.  Returns ``(code, iterations, ||W F - Q||)``.

    0. Cold start (unless ``warm``, then ``S[R_L]`` holds the start): the dual of the
       unconstrained optimum, ``l = M0 (Q - shift b0)`` (``M0 = (W D^-1 W^T)^+``,
       ``b0 = sum_i s_i W_i n_i``).
    1. Plain Levenberg-regularized Newton on g: a few iterations on most instances.
    2. If unfinished: Tikhonov continuation, maximizing ``g(l) - rho_T/2 ||l||^2`` for
       ``rho_T`` shrinking by ``TIKHONOV_FACTOR`` per stage, starting at
       ``min(hs TIKHONOV_FACTOR, TIKHONOV_START ||grad g|| / ||l||)`` (where the plain
       phase stopped, rather than back at the origin).  Feasible: ``l -> l*``;
       infeasible: the direction of ``l`` (and the filtered candidate) becomes a
       certificate, tested after every stage.
    3. Plain Newton again from the end of the continuation.

    A wrench with a component outside range(W) (rank-deficient W, e.g. two contacts)
    is infeasible with the exact certificate ``d = N N^T Q`` (``W_i^T d = 0``); the
    reachable part is still solved, so that the forces returned are meaningful.
    The inputs come in through ``S`` (the model's scratch rows, :func:`_work`) so that
    their array types (read-only or not) never cause another compilation of this
    function.

    Reuse (``reuse_ok``; the single-wrench entry): a converged solve leaves its final
    scaled point, scale and evaluation in ``S`` (rows ``R_CL``, ``R_C1``, ``R_C2``).  A
    warm start with the dual it returned gives back exactly that point when the scale
    (a power of two, so that scaling is exact) and the shift are the same, as they are
    from one control tick to the next; the first evaluation is then skipped (see
    :func:`_maximize`).  The answer meets the same criteria either way.
    """
    m = int(model[O_M])
    for k in range(6):
        S[R_CERT, k] = 0.0
    qmax = 0.0
    finite = True
    for k in range(6):
        qmax = max(qmax, abs(S[R_Q, k]))
        finite = finite and math.isfinite(S[R_Q, k]) and math.isfinite(S[R_L, k])
    n_ext = model[O_EXT]
    if n_ext > 0.0:
        # the contact model: torsions start at 0 (point contacts stay 0); an apex shift
        # above a ceiling leaves a contact no admissible force (bad input)
        for i in range(m):
            T[i] = 0.0
            o = O_GEO + GEO_COLUMNS * i
            if model[o + 7] == CONTACT_CONE and not shift * model[o + 8] <= model[o + G_HI]:
                finite = False
    if not (finite and qmax <= model[O_QLIMIT]):
        for i in range(m):
            F[i, 0] = 0.0
            F[i, 1] = 0.0
            F[i, 2] = 0.0
            margins[i] = 0.0
            T[i] = 0.0
        for k in range(6):
            dual[k] = 0.0
        return CODE_BAD_INPUT, 0, math.nan
    n_cone = model[O_NCONE]
    # The grasp's frame (flrs_core.frame): moments about the engaged contacts' centre c,
    # lengths in units of the grasp's size L; the model's geometry is already there.
    cx = model[O_CX]
    cy = model[O_CY]
    cz = model[O_CZ]
    L = model[O_L]
    linv = model[O_LINV]
    S[R_Q, 0], S[R_Q, 1], S[R_Q, 2], S[R_Q, 3], S[R_Q, 4], S[R_Q, 5], qbound = frame_wrench(
        cx, cy, cz, linv, S[R_Q, 0], S[R_Q, 1], S[R_Q, 2], S[R_Q, 3], S[R_Q, 4], S[R_Q, 5]
    )
    qmax = 0.0
    for k in range(6):
        qmax = max(qmax, abs(S[R_Q, k]))
    # The problem is homogeneous: (Q, shift) -> sigma (Q, shift) scales F and l by sigma.
    # Solve it for a force scale of order 1 (no overflow or underflow of squared norms
    # for tiny or huge wrenches) and scale the answer back at the end.
    # sigma: the power of two just above max(|Q''|, shift), so that scaling is exact
    smax = max(qmax, shift, model[O_LOMAX])
    sigma = math.ldexp(1.0, min(math.frexp(smax)[1], 1023)) if smax > 0.0 else 1.0
    S[R_BS, 0] = 1.0 / sigma
    # a warm start equal to the dual the last recorded solve returned restarts from that
    # solve's final point (see "Reuse" above); any other is taken to the grasp's frame
    reuse = (
        reuse_ok
        and warm
        and S[R_C1, 0] == 1.0
        and S[R_C1, 1] == sigma
        and S[R_C1, 2] == shift / sigma
        and S[R_L, 0] == S[R_CD, 0]
        and S[R_L, 1] == S[R_CD, 1]
        and S[R_L, 2] == S[R_CD, 2]
        and S[R_L, 3] == S[R_CD, 3]
        and S[R_L, 4] == S[R_CD, 4]
        and S[R_L, 5] == S[R_CD, 5]
    )
    if warm and not reuse:
        lm0 = S[R_L, 3] * L
        lm1 = S[R_L, 4] * L
        lm2 = S[R_L, 5] * L
        S[R_L, 0], S[R_L, 1], S[R_L, 2] = minus_cross(
            cx, cy, cz, S[R_L, 0], S[R_L, 1], S[R_L, 2], S[R_L, 3], S[R_L, 4], S[R_L, 5]
        )
        S[R_L, 3] = lm0
        S[R_L, 4] = lm1
        S[R_L, 5] = lm2
    for k in range(6):
        S[R_Q, k] /= sigma
        S[R_QR, k] = S[R_Q, k]
        S[R_L, k] = S[R_CL, k] if reuse else S[R_L, k] / sigma
    shift = shift / sigma
    qbound /= sigma
    qn = _norm6(S, R_Q)
    fscale0 = max(qn, shift * math.sqrt(n_cone), model[O_LONORM] / sigma, 1e-300)
    rank_deficient = model[O_RANKDEF] != 0.0

    null_cert = False
    if rank_deficient:
        _remove_null(model, S, R_QR)
        for k in range(6):
            S[R_DL, k] = S[R_Q, k] - S[R_QR, k]
        if _norm6(S, R_DL) > NULL_TOL * fscale0:
            null_cert = _is_certificate(model, shift, S, R_DL, fscale0)

    if not warm:
        for k in range(6):
            S[R_TMP, k] = S[R_QR, k] - shift * model[O_B0 + k]
        for a in range(6):
            t = 0.0
            for b in range(6):
                t += model[O_M0 + 6 * a + b] * S[R_TMP, b]
            S[R_L, a] = t
    if rank_deficient and not reuse:
        _remove_null(model, S, R_L)

    S[R_C1, 0] = 0.0  # the rows are about to be overwritten
    budget = max_iter
    code, it, gn = _maximize(
        model, shift, S, F, T, 0.0, True, min(budget, PLAIN_ITERATIONS), tol, qn, fscale0, reuse
    )
    budget -= it
    if code == CODE_NOT_CONVERGED and budget > 0:
        # First stage: rho_T ||l|| a small fraction of ||grad g||, so that the regularized
        # optimum l(rho_T) is about as far out as the current l.  A fixed hs * 1e-3 would
        # pull l back to ||l|| ~ ||grad g|| / (hs 1e-3) and throw away the plain phase's
        # progress on near-degenerate grasps, whose optimal dual is large.
        rho_t = model[O_HS] * TIKHONOV_FACTOR
        ln = _norm6(S, R_L)
        if ln > 0.0:
            rho_t = min(rho_t, TIKHONOV_START * gn / ln)
        rho_t /= TIKHONOV_FACTOR
        for _ in range(TIKHONOV_STAGES):
            rho_t *= TIKHONOV_FACTOR
            code, its, gn = _maximize(
                model,
                shift,
                S,
                F,
                T,
                rho_t,
                False,
                min(budget, STAGE_ITERATIONS),
                tol,
                qn,
                fscale0,
                False,
            )
            it += its
            budget -= its
            if code != CODE_NOT_CONVERGED or budget <= 0:
                break
            if _is_certificate(model, shift, S, R_L, fscale0):
                code = CODE_INFEASIBLE
                break
        if code == CODE_NOT_CONVERGED and budget > 0:
            code, its, gn = _maximize(
                model, shift, S, F, T, 0.0, True, budget, tol, qn, fscale0, False
            )
            it += its

    # the dual in the object frame: l_m = l''_m / L, l_f = l''_f + c x l_m
    dual[3] = S[R_L, 3] * sigma * linv
    dual[4] = S[R_L, 4] * sigma * linv
    dual[5] = S[R_L, 5] * sigma * linv
    dual[0], dual[1], dual[2] = minus_cross(
        cx,
        cy,
        cz,
        S[R_L, 0] * sigma,
        S[R_L, 1] * sigma,
        S[R_L, 2] * sigma,
        -dual[3],
        -dual[4],
        -dual[5],
    )
    if null_cert:
        # the null-space certificate is exact; report it even if a cone certificate
        # was found for the reachable part
        for k in range(6):
            S[R_CERT, k] = S[R_Q, k] - S[R_QR, k]
    if code == CODE_INFEASIBLE or null_cert:
        # the certificate in the object frame (same transformation as the dual), unit
        dn = _norm6(S, R_CERT)
        for k in range(6):
            S[R_CERT, k] /= dn
        d3 = S[R_CERT, 3] * linv
        d4 = S[R_CERT, 4] * linv
        d5 = S[R_CERT, 5] * linv
        S[R_CERT, 0], S[R_CERT, 1], S[R_CERT, 2] = minus_cross(
            cx, cy, cz, S[R_CERT, 0], S[R_CERT, 1], S[R_CERT, 2], -d3, -d4, -d5
        )
        S[R_CERT, 3] = d3
        S[R_CERT, 4] = d4
        S[R_CERT, 5] = d5
        dn = _norm6(S, R_CERT)
        for k in range(6):
            S[R_CERT, k] /= dn
    valid, res = _final_check(model, S, F, T, margins, qbound)  # scale-invariant criteria
    for i in range(m):
        F[i, 0] *= sigma
        F[i, 1] *= sigma
        F[i, 2] *= sigma
        margins[i] *= sigma
        if n_ext > 0.0:  # tau = gamma s = (gamma'' L) s
            T[i] *= sigma * (model[O_GEO + GEO_COLUMNS * i + G_GAMMA] * L)
        # the criteria hold for the scaled problem; the answer must also be measurable
        # (finite forces and margins) once scaled back, or it is no answer
        valid = valid and math.isfinite(F[i, 0] + F[i, 1] + F[i, 2]) and not math.isnan(margins[i])
    res *= sigma
    valid = valid and math.isfinite(res)
    if code == CODE_INFEASIBLE or null_cert:
        return CODE_INFEASIBLE, it, res
    if code == CODE_CONVERGED and not valid:
        code = CODE_FAILED
    if code == CODE_CONVERGED and reuse_ok and S[R_C1, 0] == -1.0:
        for k in range(6):
            S[R_CL, k] = S[R_L, k]
            S[R_CD, k] = dual[k]
        S[R_C1, 1] = sigma
        S[R_C1, 2] = shift
        S[R_C1, 0] = 1.0
    else:
        S[R_C1, 0] = 0.0
    return code, it, res

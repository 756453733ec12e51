"""The compiled kernel of the exact solver: semismooth Newton on the Lagrange dual.

This is the one place in :mod:`flrs_core.exact` that gives up readability for speed
(house style).  Every helper below states the mathematics it implements.  It also holds
the compiled per-grasp preparation (:func:`accept_grasp`, the fast acceptance pass of
:class:`flrs_core.Grasp`; :func:`grasp_tables` and :func:`pack_model`, the solver's
tables), so that contacts that move every tick cost tens of microseconds, not hundreds.  The entry
points are :func:`dual_newton` (one wrench; returns the function compiled for a single
signature) and :func:`dual_newton_batch` (k wrenches); both are thin loops over the same
:func:`_solve_one` on the same scratch, so a batch row is bit-for-bit the single call.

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

Memory layout (speed)
---------------------
Calls between compiled functions pay for every array argument (reference counting),
and so does the call from Python (numba's dispatcher: about 50 ns per array), so the
kernel works on few arrays: the flat per-grasp ``model`` (:func:`pack_model`, read
through the ``O_*`` offsets), which ends with the scratch matrix ``S`` (``WORK_ROWS`` x
6, :func:`work`) whose rows ``R_*`` hold the vectors and 6 x 6 matrices of the
iteration.  The single-wrench entry's model also carries a page of result slots
(:func:`paged`): each solve writes its forces, margins and dual into a slot of its own,
which the caller hands out as read-only views, so a solve allocates nothing and passes
no output arrays.  The warm-start loop of a controller (about 2 Newton steps
per tick) costs: one full evaluation (F, gradient, Hessian), one gradient-only
evaluation (the point expected to be the last, :data:`GRAD_ONLY`), two 6 x 6 L D L^T
solves and the final check; the first evaluation is reused from the previous tick.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, njit
from numba import types as nb_types
from numba.extending import intrinsic

from . import _numba_cache  # noqa: F401  (its cache locator, before the first @njit)
from .constants import RANGE_RTOL as NULL_TOL
from .constants import RANK_RTOL

__all__ = [
    "CONTACT_CONE",
    "CONTACT_FREE",
    "CONTACT_OFF",
    "CODE_CONVERGED",
    "CODE_NOT_CONVERGED",
    "CODE_INFEASIBLE",
    "CODE_FAILED",
    "CODE_BAD_INPUT",
    "GEO_COLUMNS",
    "WORK_ROWS",
    "R_CERT",
    "cone_projection",
    "certificate_quality",
    "pack_model",
    "accept_grasp",
    "grasp_tables",
    "inverse_weights",
    "model_size",
    "work",
    "dual_newton",
    "dual_newton_batch",
    "paged",
    "page_slots",
    "next_page_slots",
    "slot_views",
    "NO_SLOT",
    "BAD_PAGE",
    "PAGE_HEADER",
    "SLOT_EXTRA",
    "FIRST_PAGE_SLOTS",
]

#: Contact kinds (column 7 of the geometry table).
CONTACT_CONE = 0  # Coulomb cone (possibly shifted)
CONTACT_FREE = 1  # bi-directional: no friction constraint, appendix A.3
CONTACT_OFF = 2  # engagement 0: carries no force, appendix A.1

#: Kernel exit codes (mapped to :class:`flrs_core.result.Status` by the caller).
CODE_CONVERGED = 0
CODE_NOT_CONVERGED = 1
CODE_INFEASIBLE = 2
CODE_FAILED = 3
CODE_BAD_INPUT = 4

#: Geometry table per contact: p (3) [m], n (3), mu, kind, engagement s, then the contact
#: model (``docs/design.md``, "The contact model"): normal force bounds lo, hi [N],
#: torsional friction gamma'' (a length, in the grasp's frame's unit L) and the flag
#: "uses the model" (1.0 when lo > 0, hi < inf or gamma > 0: the kernel then takes the
#: general projection, otherwise the plain cone's).
GEO_COLUMNS = 13
G_LO, G_HI, G_GAMMA, G_EXT = 9, 10, 11, 12

#: Levenberg parameter of plain Newton: rho = hs * clip(LM_COEF ||grad|| / fscale).
LM_COEF = 1e-4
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
EPS = 2.220446049250313e-16

#: Packed model (float64, flat): header, pnull (6 x 6), M0 (6 x 6), b0 (6), geo
#: (m x GEO_COLUMNS), winv (m), kappa = 1 / (1 + mu^2) (m), bi-directional flag (m), then
#: the kernel's scratch matrix S (WORK_ROWS x 6).  See :func:`pack_model`.  The header
#: holds the grasp's frame: centre c (3) [m], length L [m] and 1 / L
#: (:mod:`flrs_core.frame`; everything after the header is in that frame), then the
#: contact model's summary: the number of contacts that use it, the largest minimum
#: normal force and the norm of the minimum forces [N] (engaged cone contacts).
(
    O_M,
    O_RANKDEF,
    O_CERT_TOL,
    O_WRENCH_RTOL,
    O_CONE_ATOL,
    O_HS,
    O_NCONE,
    O_QLIMIT,
    O_CX,
    O_CY,
    O_CZ,
    O_L,
    O_LINV,
    O_EXT,
    O_LOMAX,
    O_LONORM,
) = range(16)
O_PNULL = 16
O_M0 = O_PNULL + 36
O_B0 = O_M0 + 36
O_GEO = O_B0 + 6

#: Rows of the scratch matrix S (WORK_ROWS x 6).
R_Q, R_QR, R_L, R_LTRY, R_DL, R_GPHI, R_TMP, R_CERT, R_G1, R_G2 = range(10)
R_H1 = 10  # rows 10..15: H (lower triangle)
R_H2 = 16  # rows 16..21: H at the trial point
R_A = 22  # rows 22..27: L D L^T factor
#: ``W F(l)`` of the evaluation whose gradient is in row ``rg`` is in row ``rg + R_WOFF``.
R_WOFF = 20
R_W1, R_W2 = R_G1 + R_WOFF, R_G2 + R_WOFF  # rows 28, 29
#: The last solve's final point (scaled l), and (valid, sigma, scaled shift, sum term of
#: g, ||F||^2, gradient row), (Hessian rows, ...): see :func:`_solve_one`.
R_CL, R_C1, R_C2 = 30, 31, 32
#: The dual that solve returned (object frame, unscaled): a warm start equal to it
#: restarts from ``S[R_CL]``.
R_CD = 33
#: ``S[R_BS, 0] = 1 / sigma``, the solve's force scale (:func:`_solve_one`): the normal
#: force bounds of the model in the scaled problem are ``lo / sigma``, ``hi / sigma``.
R_BS = 34
WORK_ROWS = 35
#: A paged model (:func:`paged`) continues after the scratch with (next free slot, number
#: of slots), then the slots' forces (K x m x 3), margins (K x m), duals (K x 6),
#: certificates (K x 6) and torques (K x m): ``SLOT_EXTRA + 5 m`` doubles per slot.
PAGE_HEADER = 2
SLOT_EXTRA = 12
#: The slot :func:`dual_newton` reports when the page is full (nothing was solved).
NO_SLOT = -1
#: The slot it reports for a model without a valid page (nothing was solved).
BAD_PAGE = -2


@intrinsic
def _f64_pointer(typingctx, address):
    """``(float64 *) address``."""
    sig = nb_types.CPointer(nb_types.float64)(nb_types.intp)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


@njit(cache=True, error_model="numpy", inline="always")
def _borrowed(model):
    """``model`` (1-d, C-contiguous) as an array without a reference count.

    Every array passed to a compiled helper is reference counted with atomic
    instructions on entry and exit, about 170 ns per warm-started solve at m = 10; the
    views of a borrowed array (the scratch S, the result slot) have no count, so the
    helpers skip that.  Valid only while the caller holds ``model`` - the entry points
    do, it is their argument - and never returned or stored.  (A non-contiguous array
    is returned as it is.)
    """
    if not model.flags.c_contiguous:
        return model
    return carray(_f64_pointer(model.ctypes.data), model.shape[0])


@njit(cache=True, error_model="numpy", inline="always")
def _norm6(S, r):
    return math.sqrt(
        S[r, 0] * S[r, 0]
        + S[r, 1] * S[r, 1]
        + S[r, 2] * S[r, 2]
        + S[r, 3] * S[r, 3]
        + S[r, 4] * S[r, 4]
        + S[r, 5] * S[r, 5]
    )


@njit(cache=True, error_model="numpy", inline="always")
def _dot6(S, r, q):
    return (
        S[r, 0] * S[q, 0]
        + S[r, 1] * S[q, 1]
        + S[r, 2] * S[q, 2]
        + S[r, 3] * S[q, 3]
        + S[r, 4] * S[q, 4]
        + S[r, 5] * S[q, 5]
    )


#: Veltkamp's splitting constant 2^27 + 1 (Dekker's exact product).
SPLIT = 134217729.0


@njit(cache=True, error_model="numpy", inline="always")
def _two_product(a, b):
    """``(p, e)`` with ``p = fl(a b)`` and ``a b = p + e`` exactly (Dekker)."""
    p = a * b
    t = SPLIT * a
    ah = t - (t - a)
    al = a - ah
    t = SPLIT * b
    bh = t - (t - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit(cache=True, error_model="numpy", inline="always")
def _two_sum(a, b):
    """``(s, e)`` with ``s = fl(a + b)`` and ``a + b = s + e`` exactly (Knuth)."""
    t = a + b
    bb = t - a
    return t, (a - (t - bb)) + (b - bb)


@njit(cache=True, error_model="numpy", inline="always")
def _sub_products(a, u, v, w, z):
    """``a - u v + w z`` to about one rounding of the result, however much cancels."""
    p1, e1 = _two_product(u, v)
    p2, e2 = _two_product(w, z)
    s1, t1 = _two_sum(a, -p1)
    s2, t2 = _two_sum(s1, p2)
    return s2 + ((t1 + t2) + (e2 - e1))


#: :func:`minus_cross` uses plain arithmetic when ``|c|_inf |b|_inf`` is at most this
#: many times ``|a - c x b|_inf`` (little cancellation: its error is then below about
#: 200 eps of the result), error-free products otherwise.
CANCEL_RATIO = 16.0


@njit(cache=True, error_model="numpy", inline="always")
def _minus_cross(cx, cy, cz, a0, a1, a2, b0, b1, b2):
    """``(a - c x b, plain)``: :func:`minus_cross` and whether plain arithmetic was used."""
    r0 = a0 - (cy * b2 - cz * b1)
    r1 = a1 - (cz * b0 - cx * b2)
    r2 = a2 - (cx * b1 - cy * b0)
    cb = max(abs(cx), max(abs(cy), abs(cz))) * max(abs(b0), max(abs(b1), abs(b2)))
    if cb <= CANCEL_RATIO * max(abs(r0), max(abs(r1), abs(r2))):  # (NaN: compensated)
        return r0, r1, r2, True
    return (
        _sub_products(a0, cy, b2, cz, b1),
        _sub_products(a1, cz, b0, cx, b2),
        _sub_products(a2, cx, b1, cy, b0),
        False,
    )


@njit(cache=True, error_model="numpy", inline="always")
def minus_cross(cx, cy, cz, a0, a1, a2, b0, b1, b2):
    """``a - c x b`` (3 components) to about ``200 eps |result| + eps^2 |c| |b|``: the
    moment of ``b`` about a point ``c`` far from the origin cancels most of ``a``, and
    plain arithmetic would leave an error of ``eps |c| |b|``.  So plain arithmetic where
    little cancels (:data:`CANCEL_RATIO`; the common case, a few flops), error-free
    products (Dekker, Knuth) where much does.  Exact (``a`` itself) when ``c = 0``."""
    r0, r1, r2, _ = _minus_cross(cx, cy, cz, a0, a1, a2, b0, b1, b2)
    return r0, r1, r2


@njit(cache=True, error_model="numpy", inline="always")
def frame_wrench(cx, cy, cz, linv, q0, q1, q2, q3, q4, q5):
    """The wrench ``Q`` (object frame) in the grasp's frame (:mod:`flrs_core.frame`):
    ``(Q_f, (Q_m - c x Q_f) / L)``, and a bound on its rounding error (1-norm).

    ``linv = 1 / L`` is a power of two, so the division is exact."""
    m0, m1, m2, plain = _minus_cross(cx, cy, cz, q3, q4, q5, q0, q1, q2)
    m0 *= linv
    m1 *= linv
    m2 *= linv
    cb = max(abs(cx), max(abs(cy), abs(cz))) * (abs(q0) + abs(q1) + abs(q2))
    if plain:  # three roundings per component, each of at most |Q_m| + 2 |c| |Q_f|
        bound = 3.0 * EPS * linv * (abs(q3) + abs(q4) + abs(q5) + 6.0 * cb)
    else:
        bound = EPS * (abs(m0) + abs(m1) + abs(m2)) + 4.0 * EPS * EPS * linv * (
            abs(q3) + abs(q4) + abs(q5) + 2.0 * cb
        )
    return q0, q1, q2, m0, m1, m2, bound


@njit(cache=True, error_model="numpy")
def to_frame(center, length, Q):
    """:func:`frame_wrench` for arrays: ``(Q'' (6,), rounding bound)`` for ``Q`` (6,) and
    the frame ``center`` (3,) [m], ``length`` [m] (a power of two)."""
    out = np.empty(6)
    out[0], out[1], out[2], out[3], out[4], out[5], bound = frame_wrench(
        center[0], center[1], center[2], 1.0 / length, Q[0], Q[1], Q[2], Q[3], Q[4], Q[5]
    )
    return out, bound


@njit(cache=True, error_model="numpy")
def dual_from_frame(center, length, d):
    """A multiplier or certificate ``d''`` (6,) of the grasp's frame in the object frame:
    ``d = (d''_f + c x d_m, d_m)`` with ``d_m = d''_m / L``, so that ``d . Q = d'' . Q''``
    and ``W_i^T d`` is the same force for every contact."""
    out = np.empty(6)
    linv = 1.0 / length
    out[3] = d[3] * linv
    out[4] = d[4] * linv
    out[5] = d[5] * linv
    out[0], out[1], out[2] = minus_cross(
        center[0], center[1], center[2], d[0], d[1], d[2], -out[3], -out[4], -out[5]
    )
    return out


@njit(cache=True, error_model="numpy")
def dual_to_frame(center, length, d):
    """The inverse of :func:`dual_from_frame`: ``d'' = (d_f - c x d_m, L d_m)``."""
    out = np.empty(6)
    out[0], out[1], out[2] = minus_cross(
        center[0], center[1], center[2], d[0], d[1], d[2], d[3], d[4], d[5]
    )
    out[3] = d[3] * length
    out[4] = d[4] * length
    out[5] = d[5] * length
    return out


@njit(cache=True, error_model="numpy")
def frame_tables(P, s, size):
    """The grasp's frame of contacts ``P`` (m, 3) [m] with engagements ``s`` (m,):
    ``(center (3,), length, positions (m, 3), size)`` (:mod:`flrs_core.frame`).

    ``center`` is the centroid of the engaged contacts (of all, if none is engaged),
    ``length`` the power of two ``L <= d < 2 L``, ``d`` their largest distance from it
    (``size``, the whole grasp's, when that is 0: one engaged contact; returned as the
    last item), and
    ``positions = (P - center) / L``: each subtraction rounds once (relative to the
    result), the division is exact.
    """
    m = P.shape[0]
    n = 0
    cx = cy = cz = 0.0
    for i in range(m):
        if s[i] > 0.0:
            n += 1
            cx += P[i, 0]
            cy += P[i, 1]
            cz += P[i, 2]
    if n == 0:
        for i in range(m):
            cx += P[i, 0]
            cy += P[i, 1]
            cz += P[i, 2]
        n = m
    cx /= n
    cy /= n
    cz /= n
    d = 0.0
    for i in range(m):
        if s[i] > 0.0 or n == m:
            dx, dy, dz = P[i, 0] - cx, P[i, 1] - cy, P[i, 2] - cz
            d = max(d, math.sqrt(dx * dx + dy * dy + dz * dz))
    if not d > 0.0:
        d = size if size > 0.0 else 1.0
    length = math.ldexp(1.0, math.frexp(d)[1] - 1)
    linv = 1.0 / length
    Q = np.empty((m, 3))
    for i in range(m):
        Q[i, 0] = (P[i, 0] - cx) * linv
        Q[i, 1] = (P[i, 1] - cy) * linv
        Q[i, 2] = (P[i, 2] - cz) * linv
    center = np.empty(3)
    center[0] = cx
    center[1] = cy
    center[2] = cz
    return center, length, Q, d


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
    s = nx * zx + ny * zy + nz * zz
    vx = zx - s * nx
    vy = zy - s * ny
    vz = zz - s * nz
    r = math.sqrt(vx * vx + vy * vy + vz * vz)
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
    zn = nx * zx + ny * zy + nz * zz
    vx = zx - zn * nx
    vy = zy - zn * ny
    vz = zz - zn * nz
    r = math.sqrt(vx * vx + vy * vy + vz * vz)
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
        j00 = rho * px * px
        j10 = rho * py * px
        j11 = rho * py * py
        j20 = rho * pz * px
        j21 = rho * pz * py
        j22 = rho * pz * pz
    else:  # I - n n^T
        j00 = 1.0 - nx * nx
        j10 = -ny * nx
        j11 = 1.0 - ny * ny
        j20 = -nz * nx
        j21 = -nz * ny
        j22 = 1.0 - nz * nz
    j00 += a * gx * gx
    j10 += a * gy * gx
    j11 += a * gy * gy
    j20 += a * gz * gx
    j21 += a * gz * gy
    j22 += a * gz * gz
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
    l0 = S[rl, 0]
    l1 = S[rl, 1]
    l2 = S[rl, 2]
    l3 = S[rl, 3]
    l4 = S[rl, 4]
    l5 = S[rl, 5]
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
        px = model[o]
        py = model[o + 1]
        pz = model[o + 2]
        # y = W_i^T l = l_f + l_m x p
        yx = l0 + l4 * pz - l5 * py
        yy = l1 + l5 * px - l3 * pz
        yz = l2 + l3 * py - l4 * px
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
                nx = model[o + 3]
                ny = model[o + 4]
                nz = model[o + 5]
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
            nx = model[o + 3]
            ny = model[o + 4]
            nz = model[o + 5]
            mu = model[o + 6]
            c = shift * model[o + 8]
            zx = w * yx - c * nx
            zy = w * yy - c * ny
            zz = w * yz - c * nz
            s = nx * zx + ny * zy + nz * zz
            vx = zx - s * nx
            vy = zy - s * ny
            vz = zz - s * nz
            r = math.sqrt(vx * vx + vy * vy + vz * vz)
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
        e0 += fx
        e1 += fy
        e2 += fz
        e3 += py * fz - pz * fy
        e4 += pz * fx - px * fz
        e5 += px * fy - py * fx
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
                j00 = al * ux * ux + be * ex * ex
                j10 = al * uy * ux + be * ey * ex
                j11 = al * uy * uy + be * ey * ey
                j20 = al * uz * ux + be * ez * ex
                j21 = al * uz * uy + be * ez * ey
                j22 = al * uz * uz + be * ez * ez
            h00 += j00
            h10 += j10
            h11 += j11
            h20 += j20
            h21 += j21
            h22 += j22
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
    on the critical path; this has six divisions); row ``R_TMP`` is scratch.  Returns
    False when a pivot is not positive (H + rho I not numerically positive definite;
    the caller raises ``rho``).
    """
    for i in range(6):
        for j in range(i + 1):
            S[R_A + i, j] = S[rh + i, j]
        S[R_A + i, i] += rho
    for j in range(6):
        d = S[R_A + j, j]
        for k in range(j):
            w = S[R_A + j, k] * S[R_A + k, k]  # L_jk d_k
            S[R_TMP, k] = w
            d -= S[R_A + j, k] * w
        if not d > 0.0:
            return False
        S[R_A + j, j] = d
        r = 1.0 / d
        for i in range(j + 1, 6):
            t = S[R_A + i, j]
            for k in range(j):
                t -= S[R_A + i, k] * S[R_TMP, k]
            S[R_A + i, j] = t * r
    return True


@njit(cache=True, error_model="numpy")
def _solve_factored(S, rb, rx):
    """``S[rx] = (L D L^T)^-1 S[rb]`` with the factor of :func:`_factor` (``rx != rb``)."""
    for i in range(6):
        t = S[rb, i]
        for k in range(i):
            t -= S[R_A + i, k] * S[rx, k]
        S[rx, i] = t
    for i in range(6):
        S[rx, i] /= S[R_A + i, i]
    for i in range(5, -1, -1):
        t = S[rx, i]
        for k in range(i + 1, 6):
            t -= S[R_A + k, i] * S[rx, k]
        S[rx, i] = t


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
def _certificate_quality(model, shift, bs, S, rq, rd):
    """``(gamma, v)`` of the candidate ``d = S[rd]`` for ``Q = S[rq]``, the model's force
    bounds scaled by ``bs``.

    See :func:`certificate_quality`."""
    m = int(model[O_M])
    d0 = S[rd, 0]
    d1 = S[rd, 1]
    d2 = S[rd, 2]
    d3 = S[rd, 3]
    d4 = S[rd, 4]
    d5 = S[rd, 5]
    gamma = _dot6(S, rq, rd)
    v2 = 0.0
    for i in range(m):
        o = O_GEO + GEO_COLUMNS * i
        kind = model[o + 7]
        if kind == CONTACT_OFF:
            continue
        px = model[o]
        py = model[o + 1]
        pz = model[o + 2]
        yx = d0 + d4 * pz - d5 * py
        yy = d1 + d5 * px - d3 * pz
        yz = d2 + d3 * py - d4 * px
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
    nx = model[o + 3]
    ny = model[o + 4]
    nz = model[o + 5]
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
    nx = model[o + 3]
    ny = model[o + 4]
    nz = model[o + 5]
    mu = model[o + 6]
    qx = yx - hx
    qy = yy - hy
    qz = yz - hz
    qn = nx * qx + ny * qy + nz * qz
    tx = qx - qn * nx
    ty = qy - qn * ny
    tz = qz - qn * nz
    qt = math.sqrt(tx * tx + ty * ty + tz * tz)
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
    S = np.empty((2, 6))
    c = model[O_CX : O_CX + 3]
    S[0, 0], S[0, 1], S[0, 2], S[0, 3], S[0, 4], S[0, 5], _ = frame_wrench(
        c[0], c[1], c[2], model[O_LINV], Q[0], Q[1], Q[2], Q[3], Q[4], Q[5]
    )
    dn = dual_to_frame(c, model[O_L], d)
    for k in range(6):
        S[1, k] = dn[k]
    return _certificate_quality(model, shift, 1.0, S, 0, 1)


@njit(cache=True, error_model="numpy")
def _is_certificate(model, shift, S, rd, fscale):
    """Accept ``d = S[rd]`` when ``gamma > 0`` and ``v fscale <= cert_tol gamma``.

    On success writes ``d / ||d||`` to ``S[R_CERT]``.
    """
    gamma, v = _certificate_quality(model, shift, S[R_BS, 0], S, R_Q, rd)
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
    e0 = S[R_Q, 0]
    e1 = S[R_Q, 1]
    e2 = S[R_Q, 2]
    e3 = S[R_Q, 3]
    e4 = S[R_Q, 4]
    e5 = S[R_Q, 5]
    ff = 0.0
    worst = math.inf  # smallest margin
    for i in range(m):
        o = O_GEO + GEO_COLUMNS * i
        px = model[o]
        py = model[o + 1]
        pz = model[o + 2]
        fx = F[i, 0]
        fy = F[i, 1]
        fz = F[i, 2]
        e0 -= fx
        e1 -= fy
        e2 -= fz
        e3 -= py * fz - pz * fy
        e4 -= pz * fx - px * fz
        e5 -= px * fy - py * fx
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
        nx = model[o + 3]
        ny = model[o + 4]
        nz = model[o + 5]
        fn = fx * nx + fy * ny + fz * nz
        tx = fx - fn * nx
        ty = fy - fn * ny
        tz = fz - fn * nz
        mg = model[o + 6] * fn - math.sqrt(tx * tx + ty * ty + tz * tz)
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
    10^4 times the wrench); the kernel's :func:`_final_check` (the certify criteria)
    still decides whether the answer is CONVERGED.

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
        if not (math.isfinite(gn) and math.isfinite(phi)):
            code = CODE_FAILED
        elif gn <= tol * fscale or (
            gn <= ROUNDING_FLOOR * EPS * hs * _norm6(S, R_L) and gn <= model[O_WRENCH_RTOL] * fscale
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


def model_size(m):
    """Length of the packed model of ``m`` contacts (:func:`pack_model`)."""
    return O_GEO + (GEO_COLUMNS + 3) * m + 6 * WORK_ROWS


#: The smallest normal double.
TINY = float(np.finfo(np.float64).tiny)
# RANK_RTOL (flrs_core.constants): relative singular value below which a direction of W
# counts as unreachable.


@njit(cache=True, error_model="numpy")
def inverse_weights(s, weights, kind):
    """Kernel inverse weights ``1/w_i`` (m,), proportional to ``s_i^2 / weights_i``.

    ``s`` engagement (A.1), ``weights`` (m,) positive norm weights, ``kind`` the
    ``CONTACT_*`` codes.  Only the ratios of the weights matter for the optimum; the
    largest is scaled to 1, so that tiny engagements (s ~ 1e-300) do not underflow.  An
    engaged contact whose ratio still underflows gets the smallest normal double (an
    astronomically heavy weight: it stays a cone contact, carrying next to no force).
    Disengaged contacts get 0 (unused).
    """
    m = s.shape[0]
    winv = np.zeros(m)
    smax = 0.0
    wmin = math.inf
    for i in range(m):
        if kind[i] != CONTACT_OFF:
            smax = max(smax, s[i])
            wmin = min(wmin, weights[i])
    if smax == 0.0:
        return winv
    rmax = 0.0
    for i in range(m):
        if kind[i] != CONTACT_OFF:
            winv[i] = (s[i] / smax) ** 2 / (weights[i] / wmin)
            rmax = max(rmax, winv[i])
    if rmax >= TINY:
        for i in range(m):
            if kind[i] != CONTACT_OFF:
                winv[i] = max(winv[i] / rmax, TINY)
        return winv
    # Every ratio underflowed (engagements ~1e-200 with weights spanning 1e300): the
    # same ratios from their logarithms, the largest again scaled to 1.
    lmax = -math.inf
    for i in range(m):
        if kind[i] != CONTACT_OFF:
            winv[i] = 2.0 * (math.log(s[i]) - math.log(smax)) - (
                math.log(weights[i]) - math.log(wmin)
            )
            lmax = max(lmax, winv[i])
    for i in range(m):
        if kind[i] != CONTACT_OFF:
            winv[i] = max(math.exp(winv[i] - lmax), TINY)
    return winv


#: accept_grasp is stricter than Grasp's checks by this relative margin on its two
#: tolerance tests, so that rounding can never make it accept what they refuse.
ACCEPT_MARGIN = 1e-6


@njit(cache=True, error_model="numpy")
def accept_grasp(P, N, mu, s, limit, coincident_tol):
    """Fast acceptance of a grasp's numbers: ``(ok, unit normals (m, 3), scale [m])``.

    ``P`` (m, 3) positions [m], ``N`` (m, 3) normals (any length), ``mu`` (m,) friction,
    ``s`` (m,) engagement, all float64, object frame.  ``ok`` is True only when every
    numeric check of :class:`flrs_core.Grasp` passes (finite values, ``|p| <= limit``,
    nonzero normals, ``0 < mu <= limit``, ``0 <= s <= 1``, a finite nonzero size, no two
    contacts within ``coincident_tol`` times the size), with ``ACCEPT_MARGIN`` to spare
    on the two relative tests.  When it is False the caller runs the full checks, which
    name the problem; so this function decides nothing on its own.  The unit normals
    are computed as :func:`flrs_core.grasp._unit_rows` computes them.
    """
    m = P.shape[0]
    U = np.empty((m, 3))
    if m < 2:
        return False, U, 0.0
    big = np.empty(m)  # max |n_i| per row
    big_all = 0.0
    cx = cy = cz = 0.0
    for i in range(m):
        big[i] = 0.0
        for k in range(3):
            if not (abs(P[i, k]) <= limit and math.isfinite(N[i, k])):  # (False for NaN)
                return False, U, 0.0
            big[i] = max(big[i], abs(N[i, k]))
        if not (0.0 < mu[i] <= limit and 0.0 <= s[i] <= 1.0) or big[i] == 0.0:
            return False, U, 0.0
        big_all = max(big_all, big[i])
        cx += P[i, 0]
        cy += P[i, 1]
        cz += P[i, 2]
    # _unit_rows: rows scaled by their largest entry, then by their length; a row with
    # max |n_i| <= 1e-12 max(1, max_i |n_i|) / length counts as zero
    floor = 1e-12 * max(1.0, big_all) * (1.0 + ACCEPT_MARGIN)
    for i in range(m):
        ux, uy, uz = N[i, 0] / big[i], N[i, 1] / big[i], N[i, 2] / big[i]
        length = math.sqrt(ux * ux + uy * uy + uz * uz)
        if big[i] <= floor / length:
            return False, U, 0.0
        U[i, 0], U[i, 1], U[i, 2] = ux / length, uy / length, uz / length
    cx /= m
    cy /= m
    cz /= m
    scale = 0.0
    for i in range(m):
        dx, dy, dz = P[i, 0] - cx, P[i, 1] - cy, P[i, 2] - cz
        scale = max(scale, math.sqrt(dx * dx + dy * dy + dz * dz))
    if not (0.0 < scale < math.inf):
        return False, U, 0.0
    dmin = coincident_tol * scale * (1.0 + ACCEPT_MARGIN)
    for i in range(m):
        for j in range(i + 1, m):
            dx, dy, dz = P[i, 0] - P[j, 0], P[i, 1] - P[j, 1], P[i, 2] - P[j, 2]
            if not (math.sqrt(dx * dx + dy * dy + dz * dz) > dmin):
                return False, U, 0.0
    return True, U, scale


#: The Gram test of :func:`_full_rank_by_gram` proves rank 6 when the smallest eigenvalue
#: of ``W_e W_e^T`` exceeds this fraction of the largest (sigma_min / sigma_max > 1e-4).
GRAM_FULL_RANK = 1e-8


@njit(cache=True, error_model="numpy")
def _weighted_gram(geo, w):
    """``H = sum_i w_i W_i W_i^T`` (6, 6) over the engaged contacts of ``geo`` (kind not
    ``CONTACT_OFF``), with ``W_i = [I; [p_i]x]`` (eq. 2.13): the blocks
    ``[[sum w I, -[sum w p]x], [[sum w p]x, sum w (|p|^2 I - p p^T)]]``.  ``w`` (m,).
    A soft contact's torsion column ``(0, gamma'' n)`` (the contact model) adds
    ``w gamma''^2 n n^T`` to the moment block: ``G_i G_i^T`` instead of ``W_i W_i^T``."""
    H = np.zeros((6, 6))
    sw = spx = spy = spz = spp = 0.0
    for i in range(geo.shape[0]):
        if geo[i, 7] == CONTACT_OFF:
            continue
        wi = w[i]
        px, py, pz = geo[i, 0], geo[i, 1], geo[i, 2]
        sw += wi
        spx += wi * px
        spy += wi * py
        spz += wi * pz
        spp += wi * (px * px + py * py + pz * pz)
        for a in range(3):
            for b in range(3):
                H[3 + a, 3 + b] -= wi * geo[i, a] * geo[i, b]
        kg = geo[i, G_GAMMA]
        if kg > 0.0:
            for a in range(3):
                for b in range(3):
                    H[3 + a, 3 + b] += wi * kg * kg * geo[i, 3 + a] * geo[i, 3 + b]
    for a in range(3):
        H[a, a] = sw
        H[3 + a, 3 + a] += spp
    # [sum w p]x in the bottom-left block, its transpose (= -[.]x) top-right
    H[3, 1], H[3, 2], H[4, 0], H[4, 2], H[5, 0], H[5, 1] = -spz, spy, spz, -spx, -spy, spx
    for a in range(3):
        for b in range(3):
            H[a, 3 + b] = H[3 + b, a]
    return H


@njit(cache=True, error_model="numpy")
def _full_rank_by_gram(geo):
    """True when ``W_e`` (eq. 2.13, the engaged contacts of ``geo``) certainly has rank 6.

    The eigenvalues of ``G = W_e W_e^T`` (:func:`_weighted_gram` at unit weights) are
    the squared singular values of ``W_e``, computed to about ``eps lambda_max``, so
    ``lambda_min > GRAM_FULL_RANK lambda_max`` proves ``sigma_min > 1e-4 sigma_max``, far
    above the SVD's ``RANK_RTOL``; the SVD then has nothing to decide.  False means "not
    proved" (the caller runs the SVD).
    """
    lam = np.linalg.eigvalsh(_weighted_gram(geo, np.ones(geo.shape[0])))
    return lam[0] > GRAM_FULL_RANK * lam[5]


@njit(cache=True, error_model="numpy")
def grasp_tables(P, N, mu, s, bidirectional, cert_tol, wrench_rtol, cone_atol, wrench_limit, size):
    """:func:`model_tables` of point contacts without force bounds (today's model)."""
    m = P.shape[0]
    return model_tables(
        P,
        N,
        mu,
        s,
        bidirectional,
        np.zeros(m),
        np.full(m, math.inf),
        np.zeros(m),
        cert_tol,
        wrench_rtol,
        cone_atol,
        wrench_limit,
        size,
    )


@njit(cache=True, error_model="numpy")
def model_tables(
    P,
    N,
    mu,
    s,
    bidirectional,
    lo,
    hi,
    gamma,
    cert_tol,
    wrench_rtol,
    cone_atol,
    wrench_limit,
    size,
):
    """Geometry table, default inverse weights, the range split of W and the packed model
    of one grasp, in one compiled call (a grasp that changes every tick pays it each time).

    Parameters: ``P`` (m, 3) positions [m] and ``N`` (m, 3) unit inward normals (object
    frame), ``mu`` (m,) friction, ``s`` (m,) engagement, ``bidirectional`` (m,) bool;
    the contact model (``docs/design.md``, "The contact model"): ``lo``, ``hi`` (m,)
    normal force bounds [N] (for a bi-directional contact ``hi`` bounds ``||f||`` and
    ``lo`` is ignored), ``gamma`` (m,) torsional friction [m] (cone contacts only); the
    tolerances and wrench limit of :func:`pack_model`; ``size`` the grasp's size
    [m].  Everything is computed in the grasp's frame of :func:`frame_tables`: ``geo``
    holds the positions ``(p_i - c) / L``, the model the frame.

    Returns ``(geo, winv, pnull, U, rank, model)``: ``geo`` (m, ``GEO_COLUMNS``) with kind
    ``CONTACT_OFF`` where ``s = 0``, else ``CONTACT_FREE`` for bi-directional contacts,
    else ``CONTACT_CONE``, and the model's columns (``gamma'' = gamma / L``); ``winv``
    (m,) = :func:`inverse_weights` with unit weights;
    ``U`` (6, 6) the left singular vectors of the engaged contacts' grasp matrix ``W_e``
    (eq. 2.13, with the torsion columns ``(0, gamma'' n_i)`` of soft contacts), or the
    identity when :func:`_full_rank_by_gram` proves rank 6 without
    the SVD; ``rank`` the number of singular values above ``RANK_RTOL`` times the
    largest, and ``pnull = U_n U_n^T`` (6, 6) the projector onto the wrenches no force
    can produce (``U_n`` the last ``6 - rank`` columns); ``model`` =
    :func:`pack_model` of them.
    """
    m = P.shape[0]
    center, length, Pn, _ = frame_tables(P, s, size)
    geo = np.empty((m, GEO_COLUMNS))
    kind = np.empty(m)
    n = 0
    for i in range(m):
        for k in range(3):
            geo[i, k] = Pn[i, k]
            geo[i, 3 + k] = N[i, k]
        geo[i, 6] = mu[i]
        kind[i] = (
            CONTACT_OFF if s[i] == 0.0 else (CONTACT_FREE if bidirectional[i] else CONTACT_CONE)
        )
        geo[i, 7] = kind[i]
        geo[i, 8] = s[i]
        n += kind[i] != CONTACT_OFF
        free = bidirectional[i]
        geo[i, G_LO] = 0.0 if free else lo[i]
        geo[i, G_HI] = hi[i]
        geo[i, G_GAMMA] = 0.0 if free else gamma[i] / length
        ext = hi[i] < math.inf or (not free and (lo[i] > 0.0 or gamma[i] > 0.0))
        geo[i, G_EXT] = 1.0 if ext else 0.0
    winv = inverse_weights(s, np.ones(m), kind)
    rank = 0
    U = np.eye(6)
    if n > 0 and _full_rank_by_gram(geo):
        rank = 6  # range(W_e) is all of R^6: any orthonormal basis will do
    elif n > 0:
        n_soft = 0
        for i in range(m):
            n_soft += kind[i] != CONTACT_OFF and geo[i, G_GAMMA] > 0.0
        # W_e = [I3 ...; [p_i]x ...], eq. (2.13), then the torsion columns (0, gamma'' n_i)
        We = np.zeros((6, 3 * n + n_soft))
        j = 0
        js = 3 * n
        for i in range(m):
            if kind[i] == CONTACT_OFF:
                continue
            px, py, pz = Pn[i, 0], Pn[i, 1], Pn[i, 2]
            c = 3 * j
            We[0, c] = We[1, c + 1] = We[2, c + 2] = 1.0
            We[3, c + 1], We[3, c + 2] = -pz, py
            We[4, c], We[4, c + 2] = pz, -px
            We[5, c], We[5, c + 1] = -py, px
            j += 1
            if geo[i, G_GAMMA] > 0.0:
                for k in range(3):
                    We[3 + k, js] = geo[i, G_GAMMA] * N[i, k]
                js += 1
        # U (6, 6) is all that is needed: the thin SVD skips the 3n x 3n right factor,
        # except for one contact (3n = 3 < 6), where the full one gives U's complement
        U, sv, _ = np.linalg.svd(We, full_matrices=We.shape[1] < 6)
        if sv[0] > 0.0:
            for k in range(sv.shape[0]):
                rank += sv[k] > RANK_RTOL * sv[0]
    pnull = np.zeros((6, 6))
    for a in range(6):
        for b in range(6):
            acc = 0.0
            for k in range(rank, 6):
                acc += U[a, k] * U[b, k]
            pnull[a, b] = acc
    model = _pack_model(
        geo,
        winv,
        pnull,
        cert_tol,
        wrench_rtol,
        cone_atol,
        bidirectional,
        wrench_limit,
        center,
        length,
    )
    return geo, winv, pnull, U, rank, model


@njit(cache=True, error_model="numpy")
def _pack_model(
    geo, winv, pnull, cert_tol, wrench_rtol, cone_atol, bidirectional, wrench_limit, center, length
):
    m = geo.shape[0]
    # H0 = sum_i (1/w_i) W_i W_i^T over engaged contacts (eq. 2.13);
    # b0 = sum_i s_i W_i n_i over cone contacts = (sum s n, sum s p x n).
    H0 = _weighted_gram(geo, winv)
    b0 = np.zeros(6)
    ncone = 0
    n_ext = 0
    lomax = 0.0
    lo2 = 0.0
    for i in range(m):
        if geo[i, 7] != CONTACT_OFF and geo[i, G_EXT] != 0.0:
            n_ext += 1
        if geo[i, 7] != CONTACT_CONE:
            continue
        ncone += 1
        if geo[i, G_EXT] != 0.0:
            lomax = max(lomax, geo[i, G_LO])
            lo2 += geo[i, G_LO] * geo[i, G_LO]
        c = geo[i, 8]
        px, py, pz = geo[i, 0], geo[i, 1], geo[i, 2]
        nx, ny, nz = geo[i, 3], geo[i, 4], geo[i, 5]
        b0[0] += c * nx
        b0[1] += c * ny
        b0[2] += c * nz
        b0[3] += c * (py * nz - pz * ny)
        b0[4] += c * (pz * nx - px * nz)
        b0[5] += c * (px * ny - py * nx)
    # M0 = H0^+ (symmetric: from its eigen-decomposition, relative cutoff 1e-12)
    lam, V = np.linalg.eigh(H0)
    lmax = 0.0
    for k in range(6):
        lmax = max(lmax, abs(lam[k]))
    out = np.zeros(O_GEO + (GEO_COLUMNS + 3) * m + 6 * WORK_ROWS)  # model_size(m)
    for a in range(6):
        for b in range(6):
            acc = 0.0
            for k in range(6):
                if abs(lam[k]) > 1e-12 * lmax:
                    acc += V[a, k] * V[b, k] / lam[k]
            out[O_M0 + 6 * a + b] = acc
            out[O_PNULL + 6 * a + b] = pnull[a, b]
    rankdef = False
    for a in range(6):
        for b in range(6):
            rankdef = rankdef or pnull[a, b] != 0.0
    out[O_M] = m
    out[O_RANKDEF] = 1.0 if rankdef else 0.0
    out[O_CERT_TOL] = cert_tol
    out[O_WRENCH_RTOL] = wrench_rtol
    out[O_CONE_ATOL] = cone_atol
    out[O_HS] = max(np.trace(H0) / 6.0, 1e-300)
    out[O_NCONE] = ncone
    out[O_QLIMIT] = wrench_limit
    out[O_CX] = center[0]
    out[O_CY] = center[1]
    out[O_CZ] = center[2]
    out[O_L] = length
    out[O_LINV] = 1.0 / length
    out[O_EXT] = n_ext
    out[O_LOMAX] = lomax
    out[O_LONORM] = math.sqrt(lo2)
    for k in range(6):
        out[O_B0 + k] = b0[k]
    for i in range(m):
        for k in range(GEO_COLUMNS):
            out[O_GEO + GEO_COLUMNS * i + k] = geo[i, k]
        out[O_GEO + GEO_COLUMNS * m + i] = winv[i]
        out[O_GEO + (GEO_COLUMNS + 1) * m + i] = 1.0 / (1.0 + geo[i, 6] ** 2)
        out[O_GEO + (GEO_COLUMNS + 2) * m + i] = 1.0 if bidirectional[i] else 0.0
    return out


def pack_model(
    geo,
    winv,
    pnull,
    cert_tol,
    wrench_rtol,
    cone_atol,
    bidirectional=None,
    wrench_limit=math.inf,
    center=(0.0, 0.0, 0.0),
    length=1.0,
):
    """Pack the per-grasp kernel inputs into one flat float64 array (compiled).

    Parameters
    ----------
    geo : (m, GEO_COLUMNS) per contact ``p`` (the grasp's frame, see ``center``), unit
        inward ``n``, ``mu``, kind (``CONTACT_*``), engagement ``s`` and the contact
        model's columns (as :func:`model_tables` builds it; a table of the first 9
        columns only gets point contacts without bounds).
    winv : (m,) inverse norm weights ``1/w_i`` (> 0 for engaged contacts).
    pnull : (6, 6) projector ``N N^T`` onto the wrenches no force can produce.
    cert_tol, wrench_rtol, cone_atol : certificate acceptance and
        :func:`flrs_core.result.certify`'s tolerances.
    bidirectional : (m,) bool, optional; such contacts report margin ``inf`` even when
        disengaged (kind ``CONTACT_OFF``).  Default: the ``CONTACT_FREE`` ones.
    wrench_limit : float, largest ``|Q_k|`` the kernel accepts (above: ``CODE_BAD_INPUT``).
    center, length : the grasp's frame (:mod:`flrs_core.frame`) in which ``geo``'s
        positions are given: c (3,) [m] and L [m], a power of two.  Wrenches, warm starts,
        duals and certificates cross the kernel's boundary in the object frame.

    The cold-start data ``M0 = (W D^-1 W^T)^+`` (engaged contacts, every cone treated
    as inactive), ``b0 = sum_i s_i W_i n_i`` (cone contacts) and the Hessian scale
    ``hs = trace(W D^-1 W^T) / 6`` are computed here.  The array ends with the kernel's
    scratch rows (:func:`work`): the kernel holds the GIL, so one model serves every
    thread, and the scratch costs no extra argument per call.
    """
    geo = np.ascontiguousarray(geo, dtype=np.float64)
    if geo.shape[1] < GEO_COLUMNS:  # the first 9 columns: point contacts, no bounds
        full = np.zeros((geo.shape[0], GEO_COLUMNS))
        full[:, : geo.shape[1]] = geo
        full[:, G_HI] = math.inf
        geo = full
    if bidirectional is None:
        bidirectional = geo[:, 7] == CONTACT_FREE
    return _pack_model(
        geo,
        np.ascontiguousarray(winv, dtype=np.float64),
        np.ascontiguousarray(pnull, dtype=np.float64),
        float(cert_tol),
        float(wrench_rtol),
        float(cone_atol),
        np.ascontiguousarray(bidirectional, dtype=np.bool_),
        float(wrench_limit),
        np.ascontiguousarray(center, dtype=np.float64),
        float(length),
    )


def work(model):
    """The scratch matrix S (``WORK_ROWS`` x 6) of a packed model, paged or not (a view)."""
    m = int(model[O_M])
    o = O_GEO + (GEO_COLUMNS + 3) * m
    return model[o : o + 6 * WORK_ROWS].reshape(WORK_ROWS, 6)


@njit(cache=True, error_model="numpy", inline="always")
def _work(model):
    m = int(model[O_M])
    o = O_GEO + (GEO_COLUMNS + 3) * m
    return model[o : o + 6 * WORK_ROWS].reshape((WORK_ROWS, 6))


@njit(cache=True, error_model="numpy", inline="always")
def _start(model, S, Q, l0):
    """Copy ``Q`` and the start ``l0`` to ``S``; returns ``warm`` (False for an empty ``l0``).

    A wrench or start of the wrong length is written as NaN (CODE_BAD_INPUT).
    """
    ok = Q.shape[0] == 6
    warm = l0.shape[0] != 0
    okl = l0.shape[0] == 6 or not warm
    for k in range(6):
        S[R_Q, k] = Q[k] if ok else math.nan
        S[R_L, k] = (l0[k] if warm else 0.0) if okl else math.nan
    return warm


@njit(cache=True, error_model="numpy", inline="always")
def _page_layout(m, n_slots):
    """Where a paged model of ``m`` contacts and ``n_slots`` slots keeps its page:
    ``(header, forces, margins, duals, certificates, torques, length)``.  Slot k's
    forces start at ``forces + 3 m k``, its margins at ``margins + m k``, its dual and
    certificate at ``duals + 6 k`` and ``certificates + 6 k``, its torques at
    ``torques + m k``; ``length`` is the whole array's."""
    o = O_GEO + (GEO_COLUMNS + 3) * m + 6 * WORK_ROWS  # = model_size(m)
    forces = o + PAGE_HEADER
    margins = forces + 3 * m * n_slots
    duals = margins + m * n_slots
    certificates = duals + 6 * n_slots
    torques = certificates + 6 * n_slots
    return o, forces, margins, duals, certificates, torques, torques + m * n_slots


def _dual_newton(model, Q, l0, shift, max_iter, tol):
    """One exact solve for the wrench ``Q`` (6,) into the next free result slot of a paged
    model (:func:`paged`); returns ``(code, iterations, residual, slot)``.

    Parameters
    ----------
    model : paged per-grasp inputs, scratch and result slots, :func:`paged`.
    Q : (6,) wrench (force [N], moment [N m]) at the object origin.
    l0 : (6,) warm-start dual, or an empty array for a cold start.
    shift : float [N], cone apex shift ``c``; contact i uses ``c s_i``.
    max_iter : int, Newton iterations; tol : relative ``||W F - Q||`` target.

    Outputs (written to slot ``slot``, see :func:`slot_views`): ``F`` (m, 3) [N],
    ``margins`` (m,) [N], ``dual`` (6,), the unit certificate (6,) (zeros unless
    infeasible) and the torques ``tau`` (m,) [N m] of soft contacts (0 for the others).
    ``CODE_BAD_INPUT``: Q or the warm start is not finite or not of length
    6, or a component of Q exceeds the model's wrench limit.  ``slot`` is ``NO_SLOT`` (and nothing
    is solved) when every slot of the page is taken, ``BAD_PAGE`` when the model's length does not
    match its page header.  The slot is claimed here, while the kernel holds the GIL, so that no two
    calls, from any threads, ever write to the same one.
    """
    model = _borrowed(model)
    n = model.shape[0]
    m = int(model[O_M]) if n > O_M else 0
    o = _page_layout(m, 0)[0]
    if not (m >= 1 and o + PAGE_HEADER <= n):
        return CODE_FAILED, 0, math.nan, BAD_PAGE
    k = int(model[o])
    n_slots = int(model[o + 1])
    o, of, om, od, oc, ot, total = _page_layout(m, n_slots)
    if n != total or k < 0:
        return CODE_FAILED, 0, math.nan, BAD_PAGE
    if k >= n_slots:
        return CODE_NOT_CONVERGED, 0, math.nan, NO_SLOT
    model[o] = k + 1
    of += 3 * m * k
    om += m * k
    od += 6 * k
    oc += 6 * k
    ot += m * k
    F = model[of : of + 3 * m].reshape((m, 3))
    margins = model[om : om + m]
    dual = model[od : od + 6]
    T = model[ot : ot + m]
    S = _work(model)
    warm = _start(model, S, Q, l0)
    code, it, res = _solve_one(model, shift, warm, max_iter, tol, F, T, margins, dual, S, True)
    for a in range(6):
        model[oc + a] = S[R_CERT, a]
    return code, it, res, k


def _signature():
    """The one signature of :func:`dual_newton`.  Inputs of any layout, read-only or not,
    convert to it, so that no call compiles another version; a wrong dtype or ndim
    raises TypeError at once (the caller then checks the input)."""
    f1 = nb_types.Array(nb_types.float64, 1, "C")
    anyf1 = nb_types.Array(nb_types.float64, 1, "A", readonly=True)
    ret = nb_types.Tuple((nb_types.int64, nb_types.int64, nb_types.float64, nb_types.int64))
    return ret(f1, anyf1, anyf1, nb_types.float64, nb_types.int64, nb_types.float64)


_COMPILED = []


def dual_newton():
    """:func:`_dual_newton` compiled for :func:`_signature` (or loaded from numba's disk
    cache) on the first call of this function, which returns it."""
    if not _COMPILED:
        _COMPILED.append(njit(_signature(), cache=True, error_model="numpy")(_dual_newton))
    return _COMPILED[0]


def dual_newton_unchecked():
    """The compiled entry of :func:`dual_newton` itself, without numba's type dispatch
    (about 150 ns less per call: the dispatcher types every argument before it finds the
    one signature).  Unchecked, and a memory hazard otherwise: the caller must pass
    exactly :func:`_signature`'s types - a C-contiguous float64 model, float64 1-d ``Q``
    and ``l0`` (native byte order, any strides), a float, an int and a float - because
    the entry only compares an array's item size: an int64 array is read as float64
    bits, and an array of another ndim is accepted with its own shape and strides.
    :func:`flrs_core.exact.solve_optimal` calls it only after identity tests on the dtype and ndim,
    and the dispatcher otherwise.
    """
    d = dual_newton()
    try:  # (numba's compile result of the one signature; not a documented interface)
        (cres,) = d.overloads.values()
        return cres.entry_point
    except (AttributeError, ValueError):  # pragma: no cover - another numba: the dispatcher
        return d


#: Slots of a grasp's first page; each renewal doubles them up to :func:`page_slots`.
FIRST_PAGE_SLOTS = 16


def page_slots(m):
    """Most result slots per page for ``m`` contacts: about 64 KB of results, at least 16."""
    return max(16, 8192 // (5 * m + SLOT_EXTRA))


def next_page_slots(model):
    """Slots of the page that replaces the (paged) ``model``'s: twice as many, at most
    :func:`page_slots` - a grasp solved a few times keeps a small page, a control loop's
    grows to the largest in a few renewals."""
    m = int(model[O_M])
    return min(2 * int(model[model_size(m) + 1]), page_slots(m))


def paged(model, n_slots):
    """A copy of the packed ``model`` (with or without a page) followed by a fresh page of
    ``n_slots`` result slots, each ``F`` (m, 3), ``margins`` (m,), ``dual`` (6,),
    ``certificate`` (6,) and ``torques`` (m,) (zeros: only soft contacts write theirs).

    The single-wrench entry :func:`dual_newton` writes each solve into the next free slot,
    so that the caller can hand out views of it as results (no allocation per solve);
    a full page is replaced by a new one (:func:`paged` of the old).  The scratch, with
    the last solve's reuse record, is copied as it is: no kernel writes to a full page.
    """
    m = int(model[O_M])
    head, *_, ot, length = _page_layout(m, n_slots)
    out = np.empty(length)
    out[:head] = model[:head]
    out[head] = 0.0
    out[head + 1] = n_slots
    out[ot:] = 0.0
    return out


def slot_views(model):
    """Read-only views ``(F (K, m, 3), margins (K, m), duals (K, 6), certificates (K, 6),
    torques (K, m))`` of a page's slots."""
    m = int(model[O_M])
    n = int(model[model_size(m) + 1])
    _, f, g, d, c, t, end = _page_layout(m, n)
    views = (
        model[f:g].reshape(n, m, 3),
        model[g:d].reshape(n, m),
        model[d:c].reshape(n, 6),
        model[c:t].reshape(n, 6),
        model[t:end].reshape(n, m),
    )
    for a in views:
        a.setflags(write=False)
    return views


@njit(cache=True, error_model="numpy")
def dual_newton_batch(model, Q, l0, shift, max_iter, tol, F, margins, duals, certs, info, T):
    """:func:`_dual_newton` for ``k`` wrenches ``Q`` (k, 6), each from the same start ``l0``
    (empty: cold).

    Outputs ``F`` (k, m, 3), ``margins`` (k, m), ``duals`` (k, 6), ``certs`` (k, 6),
    ``info`` (k, 3) = (code, iterations, residual), ``T`` (k, m) torques [N m] (zeros
    in: only soft contacts write theirs); row j is exactly what
    :func:`dual_newton` returns for ``Q[j]`` when called k times in a row on the same
    model: same code path, and the same reuse of the previous solve's evaluation
    (:func:`_solve_one`), through the model's scratch, which the two entries share.
    """
    model = _borrowed(model)
    S = _work(model)
    for j in range(Q.shape[0]):
        warm = _start(model, S, Q[j], l0)
        code, it, res = _solve_one(
            model, shift, warm, max_iter, tol, F[j], T[j], margins[j], duals[j], S, True
        )
        for a in range(6):
            certs[j, a] = S[R_CERT, a]
        info[j, 0] = code
        info[j, 1] = it
        info[j, 2] = res

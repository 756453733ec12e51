"""Compiled arithmetic of the grasp's frame (:mod:`flrs_core.frame`): where a grasp's
frame is (:func:`frame_tables`), and wrenches, multipliers and certificates carried
between it and the object frame (:func:`frame_wrench`, :func:`to_frame`,
:func:`dual_from_frame`, :func:`dual_to_frame`), with error-free products where the
moment about a far centre cancels (:func:`minus_cross`; ``docs/design.md``, "The
grasp's frame"), and a contact force's wrench added to or taken from a sum
(:func:`add_contact_wrench`, :func:`sub_contact_wrench`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (its cache locator, before the first @njit)

__all__ = [
    "EPS",
    "minus_cross",
    "add_contact_wrench",
    "sub_contact_wrench",
    "frame_wrench",
    "to_frame",
    "dual_from_frame",
    "dual_to_frame",
    "frame_tables",
    "frame_tables_into",
]


EPS = 2.220446049250313e-16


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
def add_contact_wrench(e0, e1, e2, e3, e4, e5, px, py, pz, fx, fy, fz):
    """``e + W_i f = (e_f + f, e_m + p x f)`` (6 numbers): the wrench ``e`` plus that of
    the force ``f`` (3,) at ``p`` (3,) (eq. 2.13; plain arithmetic)."""
    return (
        e0 + fx,
        e1 + fy,
        e2 + fz,
        e3 + (py * fz - pz * fy),
        e4 + (pz * fx - px * fz),
        e5 + (px * fy - py * fx),
    )


@njit(cache=True, error_model="numpy", inline="always")
def sub_contact_wrench(e0, e1, e2, e3, e4, e5, px, py, pz, fx, fy, fz):
    """``e - W_i f = (e_f - f, e_m - p x f)`` (6 numbers): :func:`add_contact_wrench`
    with the force taken away."""
    return (
        e0 - fx,
        e1 - fy,
        e2 - fz,
        e3 - (py * fz - pz * fy),
        e4 - (pz * fx - px * fz),
        e5 - (px * fy - py * fx),
    )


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
    Q = np.empty((m, 3))
    center = np.empty(3)
    length, d = frame_tables_into(P, s, size, Q, center)
    return center, length, Q, d


@njit(cache=True, error_model="numpy")
def frame_tables_into(P, s, size, Q, center):
    """:func:`frame_tables` writing the positions into ``Q`` (m, 3) and the centre into
    ``center`` (3,): ``(length, size)``."""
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
    for i in range(m):
        Q[i, 0] = (P[i, 0] - cx) * linv
        Q[i, 1] = (P[i, 1] - cy) * linv
        Q[i, 2] = (P[i, 2] - cz) * linv
    center[0] = cx
    center[1] = cy
    center[2] = cz
    return length, d

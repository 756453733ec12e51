"""The grasp's own frame, in which every solver and the certificate test work.

A grasp and its wrench are given in the object frame, whose origin may be anywhere: at
the centre of the object, at the wrist, 10 km away; and in metres, whatever the size of
the object.  Moments about a far origin are large and cancel (the moment of a 1 N force
at 1e4 m is 1e4 N m, the wrench's own moment a few N m), and ``W F = Q`` to 1e-9
relative to ``max(||F||, ||Q||)`` means something else for every choice of origin and
unit.  So flrs_core works in a frame of the grasp's own:

* origin: ``c``, the centroid of the engaged contacts (of all of them if none is);
* unit of length: ``L``, the power of two with ``L <= d < 2 L``, ``d`` the largest
  distance of an engaged contact from ``c`` (the grasp's size if only one is engaged);
  a power of two, so that dividing by it is exact;
* the same axes (rotating a problem rotates its answer; nothing here depends on the axes).

There, a contact is at ``q_i = (p_i - c) / L`` (entries of order one) and a wrench
``Q = (Q_f, Q_m)`` is ``Q'' = A Q = (Q_f, (Q_m - c x Q_f) / L)``: force [N] and moment
about the centroid in units of the grasp's size [N].  The moment about ``c`` is computed
with error-free products (:func:`flrs_core._frame_kernel.minus_cross`), so its rounding
does not grow with ``|c| / L``.  Forces do not change.  A multiplier or certificate
``d''`` of the normalized problem is ``d = A^T d''`` in the object frame
(``d . Q = d'' . Q''`` and ``W_i^T d = W''_i^T d''``: the same force per contact).

Each solver also scales forces by the wrench (the exact kernel by a power of two near
``||Q''||``: exact; FLRS is homogeneous in the wrench and its offsets, so it needs no
scaling), so that translating, rotating or rescaling a problem gives the same answer
transformed, to rounding.  ``docs/design.md`` ("Numerics: the grasp's own frame") has
the reasoning and the limits.

>>> import numpy as np
>>> from flrs_core import Grasp
>>> g = Grasp([[101.0, 0, 0], [99.0, 0, 0], [100.0, 1, 0]], [[-1, 0, 0], [1, 0, 0], [0, -1, 0]])
>>> f = grasp_frame(g)
>>> f.center.round(6).tolist(), f.length
([100.0, 0.333333, 0.0], 1.0)
>>> to_frame(f, [1.0, 0, 0, 0, 0, -1 / 3]).round(12).tolist()
[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import _frame_kernel as _kern

__all__ = [
    "GraspFrame",
    "grasp_frame",
    "to_frame",
    "to_frame_with_bound",
    "dual_from_frame",
    "dual_to_frame",
    "wrench_norm",
]


class GraspFrame(NamedTuple):
    """The grasp's frame: ``center`` c (3,) [m], ``length`` L [m] (a power of two), the
    contact ``positions`` there, ``(p_i - c) / L`` (m, 3) (read-only), and ``size`` d [m],
    the distance L rounds (``L <= d < 2 L``): where a quantity must scale exactly with
    the grasp (FLRS's ``relative_offset``), moments are divided by d rather than L."""

    center: np.ndarray
    length: float
    positions: np.ndarray
    size: float
    torsional_friction: np.ndarray | None = None
    """(m,) soft-finger coefficients gamma_i / L (a length, so in units of L), read-only:
    a moment tau_i [N m] about a normal is tau_i / L [N] here, like every moment, and
    ``|tau_i| <= gamma_i f_n,i`` reads the same in both frames.  None from callers that
    build a frame without a grasp (treated as zeros)."""


def make_frame(positions, engagement, size, torsional_friction=None) -> GraspFrame:
    """The frame of contacts ``positions`` (m, 3) [m] with ``engagement`` (m,); ``size``
    [m] serves as ``d`` when at most one contact is engaged; ``torsional_friction``
    (m,) [m] or None (zeros).  (Grasp.frame caches it.)"""
    c, L, q, d = _kern.frame_tables(
        np.ascontiguousarray(positions, dtype=np.float64),
        np.ascontiguousarray(engagement, dtype=np.float64),
        float(size),
    )
    c.setflags(write=False)
    q.setflags(write=False)
    if torsional_friction is None:
        g = np.zeros(q.shape[0])
    else:
        g = np.array(torsional_friction, dtype=np.float64) / float(L)  # (L a power of two)
    g.setflags(write=False)
    return GraspFrame(c, float(L), q, float(d), g)


def wrench_norm(frame: GraspFrame, wrench) -> float:
    """``||(Q_f, (Q_m - c x Q_f) / d)||`` [N]: the wrench's norm in the grasp's frame
    with moments in units of its size d, so that it is the same number wherever the
    origin is and whatever the unit of length (FLRS's ``relative_offset``)."""
    q = to_frame(frame, wrench)
    q[3:] *= frame.length / frame.size
    return math.hypot(*q.tolist())


def grasp_frame(grasp) -> GraspFrame:
    """The :class:`GraspFrame` of a :class:`flrs_core.Grasp` (computed once per grasp)."""
    return grasp.frame


def to_frame_with_bound(frame: GraspFrame, wrench):
    """``(Q'' (6,), bound)``: the wrench (6,) [N, N m] in the grasp's frame and a bound
    on the rounding error of its moment part (1-norm, [N])."""
    Q = np.array(wrench, dtype=np.float64)  # a fresh copy: one compiled signature
    return _kern.to_frame(frame.center, frame.length, Q)


def to_frame(frame: GraspFrame, wrench) -> np.ndarray:
    """The wrench (6,) [N, N m] in the grasp's frame: ``(Q_f, (Q_m - c x Q_f) / L)`` [N]."""
    return to_frame_with_bound(frame, wrench)[0]


def dual_from_frame(frame: GraspFrame, d) -> np.ndarray:
    """A multiplier or certificate of the grasp's frame (6,) in the object frame."""
    return _kern.dual_from_frame(frame.center, frame.length, np.array(d, dtype=np.float64))


def dual_to_frame(frame: GraspFrame, d) -> np.ndarray:
    """A multiplier or certificate of the object frame (6,) in the grasp's frame."""
    return _kern.dual_to_frame(frame.center, frame.length, np.array(d, dtype=np.float64))

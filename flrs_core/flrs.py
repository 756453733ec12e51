"""The FLRS iteration of Hunter (1996), one readable function per equation.

This module is the *definition* of the Fuzzy Logic Reactive System (chapters IV-VI
and appendix A of the seed).  The compiled kernel in :mod:`flrs_core._flrs_kernel` runs the
same arithmetic in one loop for speed; the tests compare the two step by step.
Nothing here is fast, nothing here is validated: the public boundary is
:func:`flrs_core.solve`.

Frames and units
----------------
* Forces ``f_i`` [N] are in the object frame unless a name says ``local``.
* The contact frame ``T_i`` (3, 3) has columns ``(n_i, t1_i, t2_i)`` (local x = inward
  normal), so ``f_local = T_i.T @ f`` and ``f = T_i @ f_local``.  The seed's MATLAB
  ``f_sol.m`` writes ``T_i * F`` for the first conversion, which is only right for its
  symmetric frames; we use the transpose.
* Offsets (convergence offset ``dX``, stability offset ``f_c``) are forces [N] along the
  local x axis.

MATLAB semantics and where we depart (documented choices)
---------------------------------------------------------
* Steps 1-8 of ``docs/design.md`` ("Steps of one solve") follow ``f_sol.m``: error to
  the *convergence* cone, stop test on the true (or, with a stability offset, the
  stability) cone, pair weights from the ``RB_ef`` Sugeno rule base with MATLAB's
  ``cfd_wt`` singletons, the controlling contact L with the largest positive
  ``dF_i . er_i``, step (5.54), and the extrapolated step (6.7) once the same L has
  controlled three updates in a row from the fourth update on (MATLAB's
  ``numit > 3 & iq == [iq(1) iq(1) iq(1)]``).
* Iterations count internal-force updates; the seed counts its pseudoinverse start as
  one more.
* Stall - a documented departure from MATLAB.  When no ``dF_i . er_i`` is positive,
  ``f_sol.m`` leaves ``iq(1)`` (L) as it was - on the first update it is still 0 and
  MATLAB stops with an index error - and takes ``k = dF_L . er_L / ||dF_L||^2 <= 0``
  for the old L.  We stop with "not converged" instead (:func:`controlling_contact`
  returns -1), for three reasons.  (a) The seed's argument for the step (eq. 5.54 and
  the convergence discussion of chapter V) needs ``dF_L . er_L > 0``; with
  ``dF_L . er_L = 0`` MATLAB's k is 0, F does not change, the same L is kept, and the
  run ends at the iteration cap (or, once the extrapolated step (6.7) divides by that
  zero, with an infinite step) - not converged either way, only later.  (b) With
  ``dF_L . er_L < 0`` a negative k reverses the internal force that the rule base chose;
  nothing in the seed analyses that step, and after three such updates the
  extrapolated step (6.7) turns negative as well.  (c) The answer is honest in both
  cases, and ``method="auto"`` hands the wrench to the exact solver at once instead of
  after 30 useless updates.  The case is rare: none of 4,500 random grasp/wrench pairs
  (2 to 6 contacts, random normals and friction; the review of this choice) stopped
  this way.  The seed's published examples never reach it, so MATLAB's behaviour here
  produced none of its results.
* Stability offset (A.2, C code ``fc_x``): the stop test uses the contact-stability cone
  (friction cone moved inward by ``f_c``), as the text and ``cfa.c`` do; the convergence
  cone sits ``dX`` further in (``dX + f_c``, as ``main_fnl``).  MATLAB's stop test
  ignores ``fc_x`` (it is zero there).
* Transitional contacts (A.1): see :func:`transitional_start_forces` and
  :func:`internal_force_increment`.  We work in *physical* forces
  ``f_i = s_i x_i`` where ``x = W_s# Q`` are the seed's weighted forces, so that
  ``W F = Q`` holds at every step, a contact with ``s_i = 0`` carries exactly zero force
  and the start varies continuously with ``s``.  Each internal pair is used with weight
  ``s_i s_j w_ij`` (A.4's factor ``s_i`` applied to both ends, which keeps the pair in
  the null space of ``W``); MATLAB's scaling of ``er_dot_ij`` by ``CT(j)`` is kept; the
  offsets are ``s_i dX`` and ``s_i f_c`` in physical force.
* Bi-directional contacts (A.3): zero error and ``er_dot_ij = 0`` for a bi-directional
  *i*, as the text says.  ``f_sol.m`` multiplies ``er_dot_ij`` by ``BC(j)`` (the
  partner), which would forbid any internal force through a bi-directional contact; we
  follow the text.
* Rounding-noise floors (not in the seed): pair weights with ``|w| <= 1e-12`` and
  er_dot below ``1e-12 max ||er_i||`` count as zero.  Without them, a weight of 1e-16
  (a membership grade of 1e-16) is blown up by the scale-invariant step (5.54) into a
  full step, and a genuinely stalled problem oscillates up to the iteration cap instead
  of being reported as stalled.
* Ties for the controlling contact go to the first index to a relative
  :data:`TIE_RTOL` (1e-12), MATLAB's rule in exact arithmetic, so that rounding does not
  choose between mirror contacts (:func:`controlling_contact`).
* ``cos theta``, ``sin theta`` of eq. (4.3) are evaluated as ``f_y / rho``, ``f_z / rho``
  (the same numbers without trigonometry; on the axis the tangential target is zero).
* C_max (5.52): computed as ``f_sol.m`` does (zone-B1 bound, denominator
  ``sum_i (sum_j w_ij)^2``, factor ``(1+mu^2)^3 / (2 mu^2)``) but multiplied by the
  normalization ``C_dot`` that eq. (5.37)/(5.52) carry and MATLAB dropped (without it
  the bound is not in the units of k).  Reported always, applied only on request.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ._flrs_kernel import TIE_RTOL
from .constants import ER_DOT_NOISE, RANGE_RTOL, RANK_RTOL, WEIGHT_NOISE
from .frame import dual_from_frame, to_frame, wrench_norm
from .grasp import Grasp, _grasp_matrix

__all__ = [
    "RULE_BASE",
    "INPUT_CENTERS",
    "OUTPUT_SINGLETONS",
    "OUTPUT_SINGLETONS_C",
    "OUTPUT_AREAS",
    "CONVERGENCE_OFFSET",
    "MAX_ITERATIONS",
    "to_local",
    "to_object",
    "cone_violation",
    "is_outside",
    "convergence_cone_error_local",
    "normal_bounds",
    "bound_violation",
    "bounded_convergence_margin",
    "admissible_region_error_local",
    "bounded_magnitude_error",
    "contact_errors",
    "error_dot_products",
    "normalize_error_dots",
    "WEIGHT_NOISE",
    "ER_DOT_NOISE",
    "odd_power",
    "triangular_membership",
    "sugeno_weight",
    "fuzzy_pair_weights",
    "analytic_pair_weights",
    "internal_force_increment",
    "controlling_contact",
    "TIE_RTOL",
    "scale_factor",
    "extrapolated_scale_factor",
    "use_extrapolated_step",
    "convergence_bound",
    "stability_offset_from_disturbance",
    "engaged_wrench_space",
    "RANGE_RTOL",
    "RANK_RTOL",
    "range_certificate",
    "transitional_start_map",
    "transitional_start_forces",
    "reference_iteration",
]

#: ``RB_ef`` of ``main_fnl`` (1-based output set numbers): row = fuzzy set of
#: ``er_dot_ij``, column = fuzzy set of ``er_dot_ji``; sets ordered NL, NM, NS, Z, PS,
#: PM, PL.  Symmetric (Figure 4.4).
RULE_BASE = np.array(
    [
        [1, 1, 1, 2, 2, 3, 4],
        [1, 2, 2, 3, 3, 4, 5],
        [1, 2, 4, 4, 4, 5, 6],
        [2, 3, 4, 4, 4, 5, 6],
        [2, 3, 4, 4, 4, 6, 7],
        [3, 4, 5, 5, 6, 6, 7],
        [4, 5, 6, 6, 7, 7, 7],
    ],
    dtype=np.int64,
)
RULE_BASE.setflags(write=False)
#: Centres of the 7 triangular input sets, ``c_dot`` of ``gf_ini.m`` (Figure 4.5).
INPUT_CENTERS = np.array([-1.0, -0.6, -0.2, 0.0, 0.2, 0.6, 1.0])
INPUT_CENTERS.setflags(write=False)
#: Sugeno output singletons of ``gf_ini.m`` (``cfd_wt``), the MATLAB default.
OUTPUT_SINGLETONS = np.array([-1.0, -0.75, -0.35, 0.0, 0.35, 0.75, 1.0])
OUTPUT_SINGLETONS.setflags(write=False)
#: The singletons of the real-time C code ``cfaload.c`` (an option).
OUTPUT_SINGLETONS_C = np.array([-1.0, -0.5, -0.2, 0.0, 0.2, 0.5, 1.0])
OUTPUT_SINGLETONS_C.setflags(write=False)
#: ``afd_wt``: areas of the output sets, all one in MATLAB.
OUTPUT_AREAS = np.ones(7)
OUTPUT_AREAS.setflags(write=False)
#: Convergence cone offset dX [N] of ``main_fnl`` (section 6.1).
CONVERGENCE_OFFSET = 0.05
#: ``n_max`` of ``f_sol.m``: internal-force updates before giving up.
MAX_ITERATIONS = 30


# Rounding-noise floors (flrs_core.constants): ``|w_ij| <= WEIGHT_NOISE`` counts as zero
# (not in the seed: a membership grade of 1e-16, er_dot = -1 + eps, gives a weight of
# 1e-16, which the scale-invariant step (5.54) would blow up into a full step); if
# ``max |er_dot| <= ER_DOT_NOISE * max ||er_i||`` every er_dot counts as zero (errors
# orthogonal to all internal force directions).


def _dot(a, b) -> float:
    """``a . b`` summed left to right, the order of the compiled kernel (so that both
    break exact ties - symmetric grasps - the same way)."""
    acc = 0.0
    for k in range(len(a)):
        acc += a[k] * b[k]
    return acc


# --------------------------------------------------------------------------------------
# frames and cones
# --------------------------------------------------------------------------------------
def to_local(frame: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """Object-frame vector into the contact frame: ``T_i.T @ v``.

    Parameters
    ----------
    frame : (3, 3) contact frame, columns ``(n, t1, t2)`` in the object frame.
    vector : (3,) [N], object frame.

    Returns
    -------
    (3,) [N], local frame ``(normal, t1, t2)``.

    >>> T = np.array([[-1.0, 0, 0], [0, 0, 1], [0, 1, 0]]).T  # n=-x, t1=z, t2=y
    >>> to_local(T, np.array([1.0, 2.0, 3.0]))
    array([-1.,  3.,  2.])
    """
    return np.array([_dot(frame[:, c], vector) for c in range(3)])


def to_object(frame: np.ndarray, vector_local: np.ndarray) -> np.ndarray:
    """Contact-frame vector back into the object frame: ``T_i @ v_local``."""
    return np.array([_dot(frame[r], vector_local) for r in range(3)])


def cone_violation(force: np.ndarray, normal: np.ndarray, mu: float, offset: float = 0.0) -> float:
    """``fc_check`` of ``f_sol.m`` (eq. 2.32), for the cone moved inward by ``offset``.

    ``g = f - offset n``; the value ``-n . g + eta ||g||``, ``eta = 1 / sqrt(1 + mu^2)``, is
    positive iff ``g`` lies outside the Coulomb cone ``n . g >= ||g|| / sqrt(1 + mu^2)``.  With
    ``offset = f_c`` (eq. A.6) this is the contact-stability cone of appendix A.2.

    Parameters
    ----------
    force : (3,) [N], object frame.  normal : (3,) inward unit normal.
    mu : friction coefficient.  offset : [N] along the normal.

    Returns
    -------
    float [N]; > 0 means outside.
    """
    g = force - offset * normal
    eta = 1.0 / math.sqrt(1.0 + mu * mu)
    return float(-_dot(normal, g) + eta * math.sqrt(_dot(g, g)))


def is_outside(force, normal, mu, offset=0.0) -> bool:
    """Step 2: True iff the contact force violates its (stability) cone."""
    return cone_violation(force, normal, mu, offset) > 0.0


def convergence_cone_error_local(force_local: np.ndarray, mu: float, offset: float) -> np.ndarray:
    """Vector from ``f`` to the closest point of the convergence cone, local frame.

    Eqs. (4.1)-(4.3) with the convergence cone of section 6.1 (eqs. 6.1-6.5): the
    friction cone moved inward along the normal by ``offset`` (``dX``, plus ``f_c`` for
    A.2):

    ``theta = atan2(f_z, f_y)``, ``rho = sqrt(f_y^2 + f_z^2)``,
    ``dx = max((f_x + mu rho + mu^2 dX) / (1 + mu^2), dX)``,
    ``error = (dx, (dx - dX) mu cos theta, (dx - dX) mu sin theta) - f_local``.

    The ``max`` is region C of Figure 5.2 (eq. 6.5): the closest point is the apex.

    Parameters
    ----------
    force_local : (3,) [N], local frame (x = inward normal).
    mu : friction coefficient.  offset : dX [N].

    Returns
    -------
    (3,) [N], local frame.

    >>> convergence_cone_error_local(np.array([0.5, 0.5, 0.0]), 0.4, 0.05).round(4)
    array([ 0.1103, -0.2759,  0.    ])
    """
    fx, fy, fz = force_local
    rho = math.sqrt(fy * fy + fz * fz)
    if rho > 0.0:  # cos and sin of theta = atan2(f_z, f_y), eq. (4.3), without the trigonometry
        ct, st = fy / rho, fz / rho
    else:  # on the axis: the closest point is the apex, theta does not matter
        ct, st = 1.0, 0.0
    dx = (fx + mu * rho + mu * mu * offset) / (1.0 + mu * mu)
    if not dx >= offset:
        dx = offset
    target = np.array([dx, (dx - offset) * mu * ct, (dx - offset) * mu * st])
    return target - force_local


def normal_bounds(grasp):
    """The normal force bounds ``(lo, hi)`` (m,) [N] FLRS works with: the grasp's
    ``min_normal_force`` / ``max_normal_force`` (0 and +inf, today's model, when it has
    none).  Not validated here (the public boundary, :class:`flrs_core.Grasp`, checks them).
    """
    return (
        np.asarray(grasp.min_normal_force, dtype=float),
        np.asarray(grasp.max_normal_force, dtype=float),
    )


def bound_violation(
    force: np.ndarray, normal: np.ndarray, lo: float, hi: float, bidirectional: bool = False
) -> float:
    """How far a contact force is outside its normal force bounds [N]; > 0 means outside.

    Extension beyond the seed (its section 8.2 names force limits as the next step):
    ``max(lo - f_n, f_n - hi)`` with ``f_n = n . f`` for a contact with a friction cone,
    ``||f|| - hi`` for a bi-directional one (its ceiling bounds the force magnitude, its
    minimum does not apply).  ``-inf`` when nothing bounds the contact.

    Parameters
    ----------
    force : (3,) [N], object frame.  normal : (3,) inward unit normal.
    lo, hi : [N], ``0 <= lo <= hi <= inf``.  bidirectional : A.3 contact.

    >>> bound_violation(np.array([3.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), 0.5, 2.0)
    1.0
    """
    if bidirectional:
        return math.sqrt(_dot(force, force)) - hi if hi < math.inf else -math.inf
    fn = _dot(normal, force)
    return float(max(lo - fn, fn - hi))


def bounded_convergence_margin(margin: float, apex: float, lo: float, hi: float) -> float:
    """The convergence margin ``u_i`` [N] of a bounded contact: ``s_i dX`` made to fit.

    The convergence region of a contact with bounds is the stop-test region (the cone
    with apex ``apex = s_i f_c``, ``lo <= f_n <= hi``) moved inward by ``u_i`` on every
    side: cone apex ``s_i f_c + u_i`` (the seed's convergence cone, eqs. 6.1-6.5, A.2),
    floor ``lo + u_i``, ceiling ``hi - u_i``.  ``u_i = s_i dX`` unless the band of normal
    forces ``[max(lo, s_i f_c), hi]`` is narrower than ``4 s_i dX``: then a quarter of
    it, so that the target region keeps half the band (``docs/design.md``, "FLRS with
    normal force bounds").  0 when the band is empty (``hi < s_i f_c``: no force can
    pass the stop test, FLRS ends not converged).

    >>> bounded_convergence_margin(0.05, 0.0, 0.0, 0.1)
    0.025
    """
    quarter = (hi - max(lo, apex)) * 0.25
    return max(0.0, min(margin, quarter))


def admissible_region_error_local(
    force_local: np.ndarray, mu: float, apex: float, floor: float, ceiling: float
) -> np.ndarray:
    """Vector from ``f`` to the closest point of the bounded convergence region, local frame.

    The region ``{||f_t|| <= mu (f_x - apex), floor <= f_x <= ceiling}`` (x = inward
    normal) is the seed's convergence cone (:func:`convergence_cone_error_local`, eqs.
    4.1-4.3, 6.1-6.5) cut by the normal force bounds.  It is symmetric about the normal,
    so the closest point lies in the half-plane of ``f`` and the axis, at angle
    ``theta = atan2(f_z, f_y)`` (eq. 4.3); there, with ``rho = ||f_t||``, the region is
    the polygon ``x in [x_lo, ceiling]``, ``0 <= r <= mu (x - apex)``,
    ``x_lo = max(floor, apex)``, and the closest point is ``f`` itself (inside) or the
    nearest of the closest points on its three edges: the cone's side (the seed's foot
    point ``(f_x + mu rho + mu^2 apex) / (1 + mu^2)`` clamped to ``[x_lo, ceiling]``), the
    floor ``x = x_lo`` and the ceiling ``x = ceiling`` (ties in that order).  Without
    bounds (``floor <= apex``, ``ceiling = inf``) this is the seed's error.  An empty
    region (``ceiling < x_lo``) targets ``(ceiling, 0)``.

    Parameters
    ----------
    force_local : (3,) [N], local frame.  mu : friction coefficient.
    apex : the convergence cone's offset [N].  floor, ceiling : [N] on ``f_x``.

    Returns
    -------
    (3,) [N], local frame.

    >>> admissible_region_error_local(np.array([3.0, 0.1, 0.0]), 0.4, 0.05, 0.05, 1.95)
    array([-1.05,  0.  ,  0.  ])
    """
    fx, fy, fz = force_local
    rho = math.sqrt(fy * fy + fz * fz)
    if rho > 0.0:
        ct, st = fy / rho, fz / rho
    else:
        ct, st = 1.0, 0.0
    x_lo = max(floor, apex)
    if not ceiling >= x_lo:  # empty region
        xt, rt = ceiling, 0.0
    elif x_lo <= fx <= ceiling and rho <= mu * (fx - apex):  # inside: no error
        xt, rt = fx, rho
    else:
        # the cone's side, x in [x_lo, ceiling]
        xs = min(max((fx + mu * rho + mu * mu * apex) / (1.0 + mu * mu), x_lo), ceiling)
        xt, rt = xs, mu * (xs - apex)
        best = (xt - fx) ** 2 + (rt - rho) ** 2
        # the floor x = x_lo, 0 <= r <= mu (x_lo - apex)
        rl = min(rho, mu * (x_lo - apex))
        d = (x_lo - fx) ** 2 + (rl - rho) ** 2
        if d < best:
            xt, rt, best = x_lo, rl, d
        # the ceiling x = ceiling, 0 <= r <= mu (ceiling - apex)
        if ceiling < math.inf:
            rc = min(rho, mu * (ceiling - apex))
            d = (ceiling - fx) ** 2 + (rc - rho) ** 2
            if d < best:
                xt, rt = ceiling, rc
    return np.array([xt - fx, rt * ct - fy, rt * st - fz])


def bounded_magnitude_error(force: np.ndarray, ceiling: float) -> np.ndarray:
    """Error of a bi-directional contact with a ceiling (A.3 cut by ``||f|| <= ceiling``):
    ``f (ceiling / ||f|| - 1)`` [N], object frame, the vector to the closest point of the
    ball; zero inside it."""
    fnorm = math.sqrt(_dot(force, force))
    if fnorm <= ceiling:
        return np.zeros(3)
    return force * (ceiling / fnorm) - force


def contact_errors(
    grasp,
    forces: np.ndarray,
    convergence_offset: float = CONVERGENCE_OFFSET,
    stability_offset: float = 0.0,
):
    """Contact force errors ``er_f_i`` of all contacts (steps 2-3), object frame.

    A contact has an error only if it is outside its cone (stability cone with offset
    ``s_i f_c``, A.2); the error then points to the convergence cone with offset
    ``s_i (dX + f_c)`` (eqs. 4.1-4.3, 6.1-6.5, A.1, A.2).  Bi-directional contacts
    (A.3) and disengaged ones (``s_i = 0``) have zero error and never count as outside.

    With normal force bounds (extension beyond the seed, :func:`normal_bounds`): a
    contact with bounds other than ``(0, inf)`` is also outside when
    :func:`bound_violation` is positive, and its error points to the bounded convergence
    region (:func:`admissible_region_error_local`, margin
    :func:`bounded_convergence_margin`); a bi-directional contact with a ceiling is
    outside when ``||f_i|| > hi`` and its error is :func:`bounded_magnitude_error` to
    ``hi - u_i``.  Contacts without bounds follow the seed exactly.

    Parameters
    ----------
    grasp : Grasp.  forces : (m, 3) [N], object frame.
    convergence_offset : dX [N].  stability_offset : f_c [N] (eq. A.6).

    Returns
    -------
    errors : (m, 3) [N], object frame.
    outside : (m,) bool.
    """
    m = grasp.m
    lo, hi = normal_bounds(grasp)
    errors = np.zeros((m, 3))
    outside = np.zeros(m, dtype=bool)
    for i in range(m):
        s = grasp.engagement[i]
        if s == 0.0:
            continue
        bounded = lo[i] != 0.0 or hi[i] != math.inf
        if grasp.bidirectional[i]:
            if bounded and bound_violation(forces[i], grasp.normals[i], 0.0, hi[i], True) > 0.0:
                outside[i] = True
                u = bounded_convergence_margin(s * convergence_offset, 0.0, 0.0, hi[i])
                errors[i] = bounded_magnitude_error(forces[i], hi[i] - u)
            continue
        mu = grasp.friction[i]
        if not bounded:
            if is_outside(forces[i], grasp.normals[i], mu, s * stability_offset):
                outside[i] = True
                T = grasp.frames[i]
                local = to_local(T, forces[i])
                errors[i] = to_object(
                    T,
                    convergence_cone_error_local(
                        local, mu, s * (convergence_offset + stability_offset)
                    ),
                )
            continue
        if (
            is_outside(forces[i], grasp.normals[i], mu, s * stability_offset)
            or bound_violation(forces[i], grasp.normals[i], lo[i], hi[i]) > 0.0
        ):
            outside[i] = True
            apex = s * stability_offset
            u = bounded_convergence_margin(s * convergence_offset, apex, lo[i], hi[i])
            T = grasp.frames[i]
            local = to_local(T, forces[i])
            errors[i] = to_object(
                T, admissible_region_error_local(local, mu, apex + u, lo[i] + u, hi[i] - u)
            )
    return errors, outside


# --------------------------------------------------------------------------------------
# fuzzy inference
# --------------------------------------------------------------------------------------
def error_dot_products(grasp, errors: np.ndarray) -> np.ndarray:
    """``er_dot_ij = (e_ij . er_f_i) s_j`` (Figure 4.3; ``s_j`` is MATLAB's ``CT(j)``).

    Parameters
    ----------
    grasp : Grasp (uses ``internal_directions`` e_ij, p_i towards p_j, and engagement).
    errors : (m, 3) [N], object frame.

    Returns
    -------
    (m, m) [N]; the diagonal is zero.
    """
    e = grasp.internal_directions
    m = grasp.m
    d = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            d[i, j] = _dot(e[i, j], errors[i]) * grasp.engagement[j]
    return d


def normalize_error_dots(er_dot: np.ndarray, error_scale: float = 0.0, noise: float = ER_DOT_NOISE):
    """``ER_dot / max |ER_dot|`` (section 4.2, eqs. 5.9-5.10); divide by 1 if all zero.

    Parameters
    ----------
    er_dot : (m, m) [N].
    error_scale : largest contact error norm ``max_i ||er_f_i||`` [N].
    noise : if ``max |er_dot| <= noise * error_scale`` the er_dot are rounding noise and
        all count as zero (:data:`ER_DOT_NOISE`; not in the seed).

    Returns
    -------
    normalized : (m, m) in [-1, 1].
    c_dot : float [N], the divisor ``C_dot``.
    """
    c = float(np.max(np.abs(er_dot)))
    if not c > noise * error_scale:
        return np.zeros_like(er_dot), 1.0
    return er_dot / c, c


def triangular_membership(x: float, centers: np.ndarray = INPUT_CENTERS):
    """``mem_edci.m``: the two neighbouring triangular sets of ``x`` and its grades.

    ``k`` = the last centre with ``x >= c_k``; grades ``((c_{k+1} - x), (x - c_k)) /
    (c_{k+1} - c_k)`` for sets ``(k, k+1)``.  Beyond the first centre: sets (0, 1),
    grades (1, 0); at or beyond the last: sets (5, 6), grades (0, 1).

    Returns
    -------
    sets : (int, int), 0-based set numbers.  grades : (float, float) in [0, 1].

    >>> triangular_membership(0.1)
    ((3, 4), (0.5, 0.5))
    """
    n = len(centers)
    k = -1
    for idx in range(n):
        if x >= centers[idx]:
            k = idx
    if k < 0:
        return (0, 1), (1.0, 0.0)
    if k == n - 1:
        return (n - 2, n - 1), (0.0, 1.0)
    width = centers[k + 1] - centers[k]
    return (k, k + 1), (float((centers[k + 1] - x) / width), float((x - centers[k]) / width))


def sugeno_weight(
    er_dot_ij: float,
    er_dot_ji: float,
    rule_base: np.ndarray = RULE_BASE,
    centers: np.ndarray = INPUT_CENTERS,
    singletons: np.ndarray = OUTPUT_SINGLETONS,
    areas: np.ndarray = OUTPUT_AREAS,
) -> float:
    """Weight ``w_ij`` of one internal pair by Sugeno inference (section 4.3, ``f_sol.m``).

    Four rules fire (two sets for each input); the strength of a rule is
    ``min(grade_a, grade_b)``, its consequent ``rule_base[set_a, set_b]`` (1-based).
    Strengths of the same consequent add up; the weight is
    ``sum(a_k c_k S_k) / sum(a_k S_k)`` over singletons ``c_k`` with areas ``a_k``.

    Parameters
    ----------
    er_dot_ij, er_dot_ji : normalized inputs in [-1, 1].
    rule_base : (7, 7) ints 1..7.  centers, singletons, areas : (7,).

    Returns
    -------
    float in [min(singletons), max(singletons)].

    >>> round(sugeno_weight(1.0, 1.0), 6)
    1.0
    """
    strength = np.zeros(len(singletons))
    sa, ga = triangular_membership(er_dot_ij, centers)
    sb, gb = triangular_membership(er_dot_ji, centers)
    for la in range(2):
        for lb in range(2):
            strength[rule_base[sa[la], sb[lb]] - 1] += min(ga[la], gb[lb])
    num = den = 0.0
    for r in range(len(singletons)):
        num += areas[r] * singletons[r] * strength[r]
        den += areas[r] * strength[r]
    return float(num / den)


def _denoise(w: float, noise: float) -> float:
    return 0.0 if abs(w) <= noise else w


def fuzzy_pair_weights(
    er_dot_normalized: np.ndarray,
    rule_base=RULE_BASE,
    centers=INPUT_CENTERS,
    singletons=OUTPUT_SINGLETONS,
    areas=OUTPUT_AREAS,
    noise: float = WEIGHT_NOISE,
) -> np.ndarray:
    """Symmetric matrix of pair weights ``w_ij = w_ji`` by :func:`sugeno_weight` (step 5).

    Weights with ``|w| <= noise`` (:data:`WEIGHT_NOISE`) are set to zero.

    Returns
    -------
    (m, m), zero diagonal.
    """
    m = er_dot_normalized.shape[0]
    w = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1, m):
            w[i, j] = w[j, i] = _denoise(
                sugeno_weight(
                    er_dot_normalized[i, j],
                    er_dot_normalized[j, i],
                    rule_base,
                    centers,
                    singletons,
                    areas,
                ),
                noise,
            )
    return w


def odd_power(x: float, n: int) -> float:
    """``x^n`` by repeated multiplication (the kernel's order), n >= 1."""
    r = x
    for _ in range(n - 1):
        r *= x
    return r


def analytic_pair_weights(
    er_dot_normalized: np.ndarray, exponent: int = 1, noise: float = WEIGHT_NOISE
) -> np.ndarray:
    """Analytic weighting of appendix A.4, eq. (A.7): ``w_ij = ((er_ij + er_ji) / 2)^n``.

    ``n`` a positive odd integer, so that ``w`` is increasing and passes through zero
    (the convergence requirement after eq. 5.8).  The seed leaves n open; the trial
    branch of ``f_sol.m`` (``tst_flag``, ``kk = 0``) computes ``d_er / 2``, i.e. n = 1,
    the default here, chosen by measurement (``benchmarks/analytic_exponent.py``:
    n = 1 converges most often on general grasps; n = 3, 5 give smaller norms).

    Weights with ``|w| <= noise`` are set to zero.

    Returns
    -------
    (m, m) symmetric, zero diagonal, entries in [-1, 1].
    """
    m = er_dot_normalized.shape[0]
    w = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1, m):
            x = (er_dot_normalized[i, j] + er_dot_normalized[j, i]) * 0.5
            w[i, j] = w[j, i] = _denoise(odd_power(x, exponent), noise)
    return w


# --------------------------------------------------------------------------------------
# the update
# --------------------------------------------------------------------------------------
def internal_force_increment(grasp, weights: np.ndarray) -> np.ndarray:
    """``dF_i = sum_j s_i s_j w_ij e_ij`` (eqs. 4.5, 5.7, A.4), object frame [N].

    Each pair adds ``+s_i s_j w_ij e_ij`` at i and the opposite at j: equal and
    opposite along the line p_i p_j, hence in the null space of W, so ``W F = Q`` is
    kept by every step.  With all ``s = 1`` this is eq. (4.5).

    Parameters
    ----------
    grasp : Grasp
        Uses ``internal_directions`` (e_ij, unit vectors from p_i towards p_j, object
        frame) and ``engagement`` (s_i in [0, 1]).
    weights : (m, m) array
        Symmetric pair weights ``w_ij`` (dimensionless, from :func:`fuzzy_pair_weights`
        or :func:`analytic_pair_weights`); only the upper triangle ``i < j`` is read.

    Returns
    -------
    (m, 3) array [N per unit step k], object frame: the increment of every contact
    force; the whole iteration adds ``k dF`` with the step k [N] of
    :func:`scale_factor` or :func:`extrapolated_scale_factor`.

    Examples
    --------
    >>> from flrs_core import Grasp
    >>> g = Grasp([[1.0, 0, 0], [-1.0, 0, 0]], [[-1.0, 0, 0], [1.0, 0, 0]])
    >>> internal_force_increment(g, np.array([[0.0, 0.5], [0.5, 0.0]]))
    array([[-0.5,  0. ,  0. ],
           [ 0.5,  0. ,  0. ]])
    """
    m = grasp.m
    e = grasp.internal_directions
    s = grasp.engagement
    dF = np.zeros((m, 3))
    for i in range(m):
        for j in range(i + 1, m):
            w = weights[i, j] * s[i] * s[j]
            dF[i] += w * e[i, j]
            dF[j] += w * e[j, i]
    return dF


def controlling_contact(increment: np.ndarray, errors: np.ndarray) -> int:
    """Step 7: the contact L with the largest positive ``dF_i . er_f_i``; -1 if none.

    Ties go to the first such contact, as ``f_sol.m``'s strict ``>`` does in exact
    arithmetic: a later contact replaces the best so far only if its product exceeds
    the best's by more than :data:`TIE_RTOL` (1e-12) relative.  Mirror contacts of a
    symmetric grasp (the seed's spheres at 90 and 270 degrees) tie up to rounding, and
    without the tolerance the order of the floating-point operations would pick L.
    For -1 (a stall) see "Stall" in the module docs: MATLAB keeps the previous L, we
    stop.

    Parameters
    ----------
    increment : (m, 3) array [N per unit step], object frame
        ``dF`` of :func:`internal_force_increment`.
    errors : (m, 3) array [N], object frame
        Contact errors ``er_f_i`` of :func:`contact_errors` (zero for inside contacts).

    Returns
    -------
    int
        0-based index L of the controlling contact, or -1 when no ``dF_i . er_f_i`` is
        positive.

    Examples
    --------
    >>> controlling_contact(
    ...     np.array([[1.0, 0, 0], [0, 1.0, 0]]), np.array([[0.5, 0, 0], [0, 2.0, 0]])
    ... )
    1
    """
    best, L = 0.0, -1
    for i in range(errors.shape[0]):
        v = _dot(increment[i], errors[i])
        if v > best + TIE_RTOL * best:  # best >= 0
            best, L = v, i
    return L


def scale_factor(increment_L: np.ndarray, error_L: np.ndarray) -> float:
    """Eq. (5.54): ``k = (dF_L . er_L) / ||dF_L||^2``, the least-squares step for L."""
    return _dot(increment_L, error_L) / _dot(increment_L, increment_L)


def extrapolated_scale_factor(increment_L: np.ndarray, error_L: np.ndarray) -> float:
    """Eq. (6.7): ``k_bar = ||er_L||^2 / (dF_L . er_L)``, extrapolating L's progress."""
    return _dot(error_L, error_L) / _dot(increment_L, error_L)


def use_extrapolated_step(update: int, controlling_history) -> bool:
    """Section 6.2 / ``f_sol.m``: extrapolate on update ``update`` (1-based) iff
    ``update >= 4`` and the same contact controlled this and the two previous updates.

    MATLAB's test is ``numit > 3 & iq == [iq(1) iq(1) iq(1)]'``; ``numit`` is 1 at the
    pseudoinverse start and is incremented after each step, so it equals ``update``
    when the test runs (the two-contact example's "five iterations" have their
    extrapolated step at update 4).

    Parameters
    ----------
    update : int >= 1
        The internal-force update being computed (1 for the first after the start).
    controlling_history : sequence of int
        L (0-based contact index) of updates 1..update, this update's L last; at
        least ``update`` entries.

    Returns
    -------
    bool
        True: use eq. (6.7), ``k = ||er_L||^2 / (dF_L . er_L)`` [N]; False: eq. (5.54).

    Examples
    --------
    >>> use_extrapolated_step(4, [1, 2, 2, 2]), use_extrapolated_step(3, [2, 2, 2])
    (True, False)
    """
    if update < 4:
        return False
    a, b, c = (
        controlling_history[update - 1],
        controlling_history[update - 2],
        controlling_history[update - 3],
    )
    return a == b == c


def convergence_bound(
    weights: np.ndarray, er_dot_normalized: np.ndarray, c_dot: float, mu
) -> float:
    """C_max, the seed's upper bound on the step k, as ``f_sol.m`` evaluates eq. (5.52).

    ``C_max = C_dot (1+mu^2)^3 / (2 mu^2) * sum_{i<j} w_ij (er_ij + er_ji)
    / sum_i (sum_j w_ij)^2`` - the zone-B1 bound with the worst-case geometry of eqs.
    (5.34)-(5.37).  ``mu`` may be per contact; the smallest ``(1+mu^2)^3 / (2 mu^2)``
    (the conservative one) is used.  Returns ``inf`` when all weights vanish.

    Parameters
    ----------
    weights : (m, m) effective pair weights.  er_dot_normalized : (m, m).
    c_dot : the normalization of :func:`normalize_error_dots` [N].  mu : float or (m,).
    """
    factor = math.inf
    for mu_i in np.atleast_1d(np.asarray(mu, dtype=float)).tolist():
        a = 1.0 + mu_i * mu_i
        factor = min(factor, a * a * a / (2.0 * mu_i * mu_i))
    m = weights.shape[0]
    num = 0.0
    for i in range(m):
        for j in range(i + 1, m):
            num += weights[i, j] * er_dot_normalized[i, j] + weights[j, i] * er_dot_normalized[j, i]
    den = 0.0
    for i in range(m):
        row = 0.0
        for j in range(m):
            row += weights[i, j]
        den += row * row
    if den == 0.0:
        return math.inf
    return c_dot * factor * num / den


def stability_offset_from_disturbance(disturbance: float, mu: float) -> float:
    """Eq. (A.6): stability cone offset ``||f_c|| = sqrt(mu^2 + 1) / mu * a_c`` [N].

    Parameters
    ----------
    disturbance : a_c [N], bound on the contact disturbance force (eq. A.5).
    mu : friction coefficient (use the smallest of the grasp).

    >>> round(stability_offset_from_disturbance(0.1, 0.4), 6)
    0.269258
    """
    return math.sqrt(mu * mu + 1.0) / mu * disturbance


def engaged_wrench_space(grasp):
    """The grasp's frame and the wrenches the engaged contacts cannot make.

    Range membership is decided from ``W_e``, the grasp matrix of the contacts with
    ``s_i > 0`` at unit weight (an engaged contact may carry any force in its cone,
    however small ``s_i``; see :func:`range_certificate`), in the grasp's own frame
    (:mod:`flrs_core.frame`): moments about the engaged contacts' centroid ``c``,
    lengths in units of their size ``L``, ``Q'' = (Q_f, (Q_m - c x Q_f) / L)``; there
    ``W''_e`` is the grasp matrix of the points ``(p_i - c) / L``, whose entries are of
    order one, so the decision does not depend on where the object origin is or on
    the grasp's size.  Its SVD gives the rank (singular values above ``RANK_RTOL``
    times the largest, the exact solver's rule: :mod:`flrs_core._dual_kernel`) and the
    projector onto the complement of its range.

    Parameters
    ----------
    grasp : Grasp

    Returns
    -------
    frame : :class:`flrs_core.frame.GraspFrame`
    pnull : (6, 6) orthogonal projector onto the complement of ``range(W''_e)`` (zero for
        a grasp that can make every wrench direction, the identity when no contact is
        engaged).
    """
    fr = grasp.frame
    on = np.asarray(grasp.engagement) > 0.0
    if not on.any():
        return fr, np.eye(6)
    U, sv, _ = np.linalg.svd(_grasp_matrix(np.asarray(fr.positions)[on]), full_matrices=True)
    rank = int(np.sum(sv > RANK_RTOL * sv[0])) if sv[0] > 0.0 else 0
    Un = U[:, rank:]
    return fr, Un @ Un.T


# RANK_RTOL (a relative singular value below which a wrench direction counts as
# unreachable) and RANGE_RTOL (a wrench is outside the range of the engaged contacts'
# grasp matrix when more than RANGE_RTOL of it lies outside, in the grasp's frame: one
# range test for every solver) are those of flrs_core.constants.


def range_certificate(grasp, wrench: np.ndarray, space=None):
    """Is ``Q`` outside ``range(W_e)``?  Returns ``(d, fraction)``.

    ``z = N Q''`` (``N`` the projector of :func:`engaged_wrench_space`, ``Q''`` the
    wrench in the grasp's frame) is the component of ``Q''`` outside ``range(W''_e)``;
    ``fraction = ||z|| / ||Q''||`` (0 for ``Q = 0``).  When ``fraction > RANGE_RTOL``, no
    forces of the engaged contacts make ``Q`` - whatever the cones - and ``z`` (in the
    object frame, :func:`flrs_core.frame.dual_from_frame`, unit length) proves it:
    ``W_i^T d = W''_i^T z = 0`` for every engaged contact i, so ``d . (W F) = 0`` for
    every admissible F, while ``d . Q = z . Q'' = ||z||^2 > 0`` (up to the unit scaling).
    Otherwise ``d`` is None.

    FLRS claims infeasibility only in this case, and only when the exact solver's test
    of the same certificate agrees (:func:`flrs_core.exact.certificate_quality`; see
    :mod:`flrs_core.api`): internal forces never change ``W F``, so a wrench outside
    the range can never be reached, and one inside it is left to the iteration and
    the final certification.
    """
    fr, N = engaged_wrench_space(grasp) if space is None else space
    q = to_frame(fr, wrench)
    if not np.any(N):
        return None, 0.0
    z = N @ q
    qn = _robust_norm(q)
    fraction = _robust_norm(z) / qn if qn > 0.0 else 0.0
    if not fraction > RANGE_RTOL:
        return None, fraction
    d = dual_from_frame(fr, z)
    return d / _robust_norm(d), fraction


def _robust_norm(x) -> float:
    a = float(np.max(np.abs(x))) if np.size(x) else 0.0
    return a * float(np.linalg.norm(np.asarray(x) / a)) if 0.0 < a < math.inf else a


def transitional_start_map(grasp, space=None) -> np.ndarray:
    """The (3m, 6) matrix ``M = S (W''_s)#`` of the FLRS start ``F = M Q''`` (A.1).

    ``S = diag(s_i I3)``, ``W''_s = W'' S`` (eq. A.3) with ``W''`` the grasp matrix in the
    grasp's frame and ``Q''`` the wrench there (:mod:`flrs_core.frame`; ``space`` is
    accepted for compatibility and unused).  For a wrench in the range of W this is the
    seed's ``S W_s# Q`` (the same minimum-norm weighted solution, in coordinates where
    ``W`` is well scaled: 1e12 m from the origin works as well as 1 m).  Rows of a
    disengaged contact are exactly zero; the entries of an engaged contact's rows are
    of the order of its physical force, however small ``s_i``.
    """
    on = np.asarray(grasp.engagement) > 0.0
    M = np.zeros((3 * grasp.m, 6))
    if not on.any():
        return M
    s3 = np.repeat(np.asarray(grasp.engagement, dtype=np.float64), 3)
    Wn = _grasp_matrix(np.asarray(grasp.frame.positions))
    M[:] = s3[:, None] * np.linalg.pinv(Wn * s3[None, :])
    M[s3 == 0.0] = 0.0
    return M


def transitional_start_forces(grasp, wrench: np.ndarray, start_map=None) -> np.ndarray:
    """Step 1 with transitional contacts (eq. 5.2, appendix A.1): physical start forces.

    ``x = W_s# Q`` is the minimum-norm solution in the seed's weighted variables
    (``W_s = W diag(s_i I3)``, eq. A.3); the physical force of contact i is
    ``f_i = s_i x_i``, so ``W F = W_s x = Q``, ``f_i = 0`` exactly for ``s_i = 0`` and F
    is continuous in s.  With all ``s_i = 1`` this is ``W# Q``.

    Computed in the grasp's frame as ``F0 = M Q''`` (:func:`transitional_start_map`)
    followed by one step of iterative refinement, ``F = F0 + M (Q'' - W'' F0)``:
    ``cond(W_s)`` grows like ``1 / min s_i``, and without the refinement
    ``||W F0 - Q||`` is ``eps cond(W_s)`` relative (1e-8 for ``s_i = 1e-8``), far above the
    1e-9 of the certification.  The refinement brings it back to rounding, relative to
    ``||F||``, for engagements down to about 1e-12.  What the refinement cannot restore
    is the *minimum-norm* property: the pseudoinverse of the graded ``W_s`` is accurate
    only to about ``eps / min(s)^2`` relative, so below ``s ~ 1e-8`` the start may carry
    large spurious internal forces (``||F|| ~ 1e6`` N for ``s = 1e-12`` on a unit
    wrench); the iteration and the certification then say how far that gets.  A
    disengaged contact's force is exactly zero whatever ``s`` the others have.

    Parameters
    ----------
    grasp : Grasp.  wrench : (6,) [N, N m], object frame.
    start_map : (3m, 6), optional, :func:`transitional_start_map` (computed if None).

    Returns
    -------
    (m, 3) [N], object frame.
    """
    M = transitional_start_map(grasp) if start_map is None else start_map
    Q = to_frame(grasp.frame, wrench)
    F = np.array([_dot(M[r], Q) for r in range(3 * grasp.m)])
    P = np.asarray(grasp.frame.positions)
    res = Q.copy()
    for i in range(grasp.m):  # Q'' - W'' F in the kernel's order
        fx, fy, fz = F[3 * i : 3 * i + 3]
        px, py, pz = P[i]
        res[0] -= fx
        res[1] -= fy
        res[2] -= fz
        res[3] -= py * fz - pz * fy
        res[4] -= pz * fx - px * fz
        res[5] -= px * fy - py * fx
    F = F + np.array([_dot(M[r], res) for r in range(3 * grasp.m)])
    return F.reshape(grasp.m, 3)


def reference_iteration(
    grasp: Grasp,
    wrench: ArrayLike,
    *,
    convergence_offset: float = CONVERGENCE_OFFSET,
    stability_offset: float = 0.0,
    max_iterations: int = MAX_ITERATIONS,
    extrapolate: bool = True,
    weighting: str = "fuzzy",
    analytic_exponent: int = 1,
    rule_base: ArrayLike = RULE_BASE,
    input_centers: ArrayLike = INPUT_CENTERS,
    output_singletons: ArrayLike = OUTPUT_SINGLETONS,
    output_areas: ArrayLike = OUTPUT_AREAS,
    apply_c_max: bool = False,
    relative_offset: bool = False,
) -> dict:
    """The whole FLRS iteration (Figure 4.1, steps 1-8) from the functions above.

    ``relative_offset=True`` uses ``convergence_offset * ||Q''||`` as dX (``Q''`` the
    wrench in the grasp's frame with moments over its size,
    :func:`flrs_core.frame.wrench_norm`; not in the seed;
    makes FLRS scale invariant, see :mod:`flrs_core.api`).  The grasp's normal force
    bounds apply (:func:`contact_errors`).

    Slow and unvalidated: the readable definition against which the compiled kernel is
    tested.  Returns a dict with ``forces`` (k+1, m, 3), ``errors`` (k+1, m, 3),
    ``controlling`` (k,), ``steps`` (k,), ``c_max`` (k,), ``extrapolated`` (k,),
    ``weights`` (k, m, m) (effective, including ``s_i s_j``) and ``reason``: one of
    ``"converged"``, ``"max_iterations"``, ``"no_error_reduction"`` (all er_dot zero),
    ``"no_controlling_contact"`` (no positive dF . er), ``"not_in_range"`` (the wrench is
    outside the range of the engaged contacts' grasp matrix, :func:`range_certificate`;
    no iteration).
    """
    wrench = np.asarray(wrench, dtype=float)
    if relative_offset:
        convergence_offset = convergence_offset * wrench_norm(grasp.frame, wrench)
    F = transitional_start_forces(grasp, wrench)
    hist: dict[str, list] = {
        k: []
        for k in ("forces", "errors", "controlling", "steps", "c_max", "extrapolated", "weights")
    }
    s = grasp.engagement
    Ls = []
    reason = "max_iterations"
    t = 0
    outside_range = range_certificate(grasp, wrench)[0] is not None
    while not outside_range:
        errors, outside = contact_errors(grasp, F, convergence_offset, stability_offset)
        hist["forces"].append(F.copy())
        hist["errors"].append(errors)
        if not outside.any():
            reason = "converged"
            break
        if t >= max_iterations:
            break
        scale = max(math.sqrt(_dot(e, e)) for e in errors)
        er_dot, c_dot = normalize_error_dots(error_dot_products(grasp, errors), scale)
        if not np.any(er_dot != 0.0):
            reason = "no_error_reduction"
            break
        if weighting == "fuzzy":
            w = fuzzy_pair_weights(
                er_dot, rule_base, input_centers, output_singletons, output_areas
            )
        else:
            w = analytic_pair_weights(er_dot, analytic_exponent)
        w_eff = w * s[:, None] * s[None, :]
        dF = internal_force_increment(grasp, w)
        L = controlling_contact(dF, errors)
        if L < 0:
            reason = "no_controlling_contact"
            break
        Ls.append(L)
        extr = extrapolate and use_extrapolated_step(t + 1, Ls)
        k = extrapolated_scale_factor(dF[L], errors[L]) if extr else scale_factor(dF[L], errors[L])
        cmax = convergence_bound(w_eff, er_dot, c_dot, grasp.friction)
        if apply_c_max and cmax > 0.0 and k > cmax:
            k = cmax
        F = F + k * dF
        t += 1
        hist["controlling"].append(L)
        hist["steps"].append(k)
        hist["c_max"].append(cmax)
        hist["extrapolated"].append(extr)
        hist["weights"].append(w_eff)
    m = grasp.m
    if outside_range:
        reason = "not_in_range"
        hist["forces"].append(F.copy())
        hist["errors"].append(np.zeros((m, 3)))
    out = {
        "forces": np.array(hist["forces"]).reshape(-1, m, 3),
        "errors": np.array(hist["errors"]).reshape(-1, m, 3),
        "controlling": np.array(hist["controlling"], dtype=np.int64),
        "steps": np.array(hist["steps"], dtype=float),
        "c_max": np.array(hist["c_max"], dtype=float),
        "extrapolated": np.array(hist["extrapolated"], dtype=bool),
        "weights": np.array(hist["weights"]).reshape(-1, m, m),
        "reason": reason,
        "iterations": t,
    }
    return out

"""The one compiled FLRS kernel (numba): the whole iteration of :mod:`flrs_core.flrs`.

Readability is traded for speed here only.  Every block names the function of
:mod:`flrs_core.flrs` that defines it; the tests run both on several grasps and compare
the histories step by step.  All scratch arrays are allocated once per call (once per
batch in :func:`flrs_batch`), never inside the iteration loop.

Every function is compiled with ``error_model="numpy"``: a division by zero (a friction
coefficient whose square underflows, an increment whose squared norm underflows) gives
inf/nan like numpy instead of raising ``ZeroDivisionError`` from inside the kernel; the
iteration then ends as ``NON_FINITE`` (or fails the final certification), never as a
false ``CONVERGED``.

Packed inputs (built once per grasp / per option set by :mod:`flrs_core._flrs_driver`)
-------------------------------------------------------------------------------
Positions and wrenches are those of the grasp's own frame (:mod:`flrs_core.frame`):
the kernel takes the wrench in the object frame and moves it there first (moments about
the engaged contacts' centroid c, lengths in units of the grasp's size L); forces are
the same in both frames.

``geo`` (m, GEO_E + 3m) float64, one row per contact:
    ``[0:3]`` position ``(p_i - c) / L`` (the grasp's frame), ``[3:6]`` inward normal
    n_i, ``[6:15]`` frame T_i row-major (columns n, t1, t2), ``[15]`` mu_i, ``[16]``
    engagement s_i, ``[17]`` 1.0 if bi-directional, ``[18:36]`` rows 3i..3i+2 of the
    start map ``M = S (W''_s)#`` (3 x 6 row-major,
    :func:`~flrs_core.flrs.transitional_start_map`; zero for a disengaged contact),
    ``[36]`` min normal force lo_i [N], ``[37]`` max normal force hi_i [N] (inf: none;
    the force magnitude's for a bi-directional contact), ``[38 + 3j : 41 + 3j]`` e_ij.
``rng`` float64 (RG_SIZE,), the frame and the range test of
    :func:`~flrs_core.flrs.range_certificate`: ``[0]`` 1.0 if W_e has rank < 6,
    ``[1:4]`` c [m], ``[4]`` L [m], ``[5]`` 1 / L, ``[6:42]`` the projector onto the
    complement of range(W''_e) (6 x 6 row-major; the exact solver's, so that both make
    one range decision), ``[42]`` L / d (d the grasp's size: the relative offset's
    moments are in units of d, exactly proportional to the grasp).
``fpar`` float64: ``[0]`` dX [N], ``[1]`` f_c [N], ``[2:9]`` input centres,
    ``[9:16]`` output singletons, ``[16:23]`` output areas, ``[23:72]`` the rule base
    as floats 1..7, row-major: ``fpar[23 + 7 a + b]`` is ``rule_base[a, b]``, the
    output set for (set a of er_dot_ij, set b of er_dot_ji), i < j - ``f_sol.m``'s
    ``RB_ef(mf_ERd(jj, l), mf_ERd(ii, k))`` with ``jj`` indexing ``er_dot_ij``.
``ipar`` int64: ``[0]`` max iterations, ``[1]`` extrapolate, ``[2]`` weighting
    (0 fuzzy, 1 analytic), ``[3]`` analytic exponent, ``[4]`` apply C_max,
    ``[5]`` record history, ``[6]`` relative offset (dX is multiplied by ||Q''||, moments over d),
    ``[7]`` skip the range test (the caller found the wrench's certificate wanting).

Outputs: forces (m, 3) [N], margins (m,) [N] (the smallest slack of the cone and the
normal force bounds, ``inf`` for a bi-directional contact without a ceiling, as
:func:`flrs_core.result.friction_margin`), ``info`` (INFO_SIZE,):
``[status code, iterations, residual (the grasp's frame), last C_max, certified (0/1),
fraction of the wrench outside range(W_e)]``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (its cache locator, before the first @njit)
from ._frame_kernel import add_contact_wrench, frame_tables, frame_wrench, sub_contact_wrench
from ._grasp_kernel import (
    _full_rank_by_gram,
    _inverse_where_proved,
    _weighted_gram,
    buffer_parts,
    grasp_tables,
)
from ._model_layout import CONTACT_CONE, CONTACT_OFF, GEO_COLUMNS
from .constants import (
    CONE_ATOL,
    ER_DOT_NOISE,
    RANGE_RTOL,
    WEIGHT_NOISE,
    WRENCH_RTOL,
)
from .constants import MAGNITUDE_LIMIT as WRENCH_LIMIT

# layout of geo rows
GEO_POS, GEO_NORMAL, GEO_FRAME, GEO_MU, GEO_S, GEO_BIDIR, GEO_START, GEO_LO, GEO_HI, GEO_E = (
    0,
    3,
    6,
    15,
    16,
    17,
    18,
    36,
    37,
    38,
)
# layout of fpar
FP_DX, FP_FC, FP_CENTERS, FP_SINGLETONS, FP_AREAS, FP_RULES, FP_SIZE = 0, 1, 2, 9, 16, 23, 72
# layout of ipar
(
    IP_MAXIT,
    IP_EXTRAP,
    IP_WEIGHTING,
    IP_EXPONENT,
    IP_CMAX,
    IP_HISTORY,
    IP_RELATIVE,
    IP_NO_RANGE,
    IP_SIZE,
) = range(9)
# layout of rng
RG_K, RG_CENTER, RG_L, RG_LINV, RG_PNULL, RG_MSCALE, RG_SIZE = 0, 1, 4, 5, 6, 42, 43
INFO_SIZE = 6
# history step columns
HS_L, HS_K, HS_CMAX, HS_EXTRAP = 0, 1, 2, 3

# status codes
CONVERGED = 0
MAX_ITERATIONS = 1
NO_ERROR_REDUCTION = 2  # every er_dot is zero while a contact is outside
NO_CONTROLLING_CONTACT = 3  # no contact with dF_i . er_i > 0
WRENCH_NOT_IN_RANGE = 4  # Q outside range(W_e): no forces can produce Q
NON_FINITE = 5  # the iteration overflowed
NOT_CERTIFIED = 6  # stop test passed but the certify() criteria did not
BAD_WRENCH = 7  # non-finite wrench (raised as FLRSInputError)

# WRENCH_RTOL, CONE_ATOL, RANGE_RTOL, WEIGHT_NOISE, ER_DOT_NOISE and WRENCH_LIMIT
# (= MAGNITUDE_LIMIT, the largest |Q_c| accepted) come from flrs_core.constants.
TINY = np.finfo(np.float64).tiny
EPS = np.finfo(np.float64).eps
#: Tie tolerance of the controlling contact (step 7): a contact replaces the best so far
#: only if its ``dF_i . er_i`` exceeds the best's by more than TIE_RTOL relative, so that
#: mirror contacts of a symmetric grasp, whose products tie up to rounding, go to the
#: first index (``f_sol.m``'s strict ``>`` in exact arithmetic) whatever the order of the
#: floating-point operations.  The one definition: :mod:`flrs_core.flrs` imports it
#: (defined here, not there, because numba freezes globals into the cached machine code
#: and re-validates its disk cache against this file only).
TIE_RTOL = 1e-12


#: Sums of squares inside (SQ_LOW, SQ_HIGH) are exact enough for sqrt; outside, norms are
#: rescaled by the largest component so that 1e-300 N forces are measured as well as 1 N
#: (a squared 1e-200 underflows to 0 and would hide a tangential force).
SQ_LOW = 1e-290
SQ_HIGH = 1e290


@njit(cache=True, inline="always", error_model="numpy")
def _norm3(x, y, z):
    """``sqrt(x^2 + y^2 + z^2)`` without underflow or overflow (plain formula in range)."""
    s = x * x + y * y + z * z
    if s > SQ_LOW and s < SQ_HIGH:
        return math.sqrt(s)
    a = max(abs(x), abs(y), abs(z))
    if not (a > 0.0 and a < math.inf):  # zero, inf or nan
        return math.sqrt(s)
    x = x / a
    y = y / a
    z = z / a
    return a * math.sqrt(x * x + y * y + z * z)


@njit(cache=True, inline="always", error_model="numpy")
def _to_local(geo, i, F):
    """Contact i's force in its own frame, ``T_i^T f_i`` (flrs.to_local): (f_n, f_t1, f_t2)."""
    return (
        geo[i, GEO_FRAME + 0] * F[i, 0]
        + geo[i, GEO_FRAME + 3] * F[i, 1]
        + geo[i, GEO_FRAME + 6] * F[i, 2],
        geo[i, GEO_FRAME + 1] * F[i, 0]
        + geo[i, GEO_FRAME + 4] * F[i, 1]
        + geo[i, GEO_FRAME + 7] * F[i, 2],
        geo[i, GEO_FRAME + 2] * F[i, 0]
        + geo[i, GEO_FRAME + 5] * F[i, 1]
        + geo[i, GEO_FRAME + 8] * F[i, 2],
    )


@njit(cache=True, inline="always", error_model="numpy")
def _membership(x, fpar):
    """triangular_membership (mem_edci.m): returns (set_a, set_b, grade_a, grade_b)."""
    k = -1
    for idx in range(7):
        if x >= fpar[FP_CENTERS + idx]:
            k = idx
    if k < 0:
        return 0, 1, 1.0, 0.0
    if k == 6:
        return 5, 6, 0.0, 1.0
    c0 = fpar[FP_CENTERS + k]
    c1 = fpar[FP_CENTERS + k + 1]
    width = c1 - c0
    return k, k + 1, (c1 - x) / width, (x - c0) / width


@njit(cache=True, inline="always", error_model="numpy")
def _sugeno(a, b, fpar, strength):
    """sugeno_weight: four rules, strengths summed per singleton, weighted average."""
    for r in range(7):
        strength[r] = 0.0
    sa0, sa1, ga0, ga1 = _membership(a, fpar)
    sb0, sb1, gb0, gb1 = _membership(b, fpar)
    strength[int(fpar[FP_RULES + 7 * sa0 + sb0]) - 1] += min(ga0, gb0)
    strength[int(fpar[FP_RULES + 7 * sa0 + sb1]) - 1] += min(ga0, gb1)
    strength[int(fpar[FP_RULES + 7 * sa1 + sb0]) - 1] += min(ga1, gb0)
    strength[int(fpar[FP_RULES + 7 * sa1 + sb1]) - 1] += min(ga1, gb1)
    num = 0.0
    den = 0.0
    for r in range(7):
        area = fpar[FP_AREAS + r]
        num += area * fpar[FP_SINGLETONS + r] * strength[r]
        den += area * strength[r]
    return num / den


@njit(cache=True, error_model="numpy")
def _flrs_core(
    Qo, geo, rng, fpar, ipar, F, err, dF, erd, w, strength, margin, info, hF, hE, hW, hS, Q
):
    """Run FLRS for one wrench Qo (6,) (object frame) into F (m, 3), margin (m,), info
    (INFO_SIZE,); ``Q`` (6,) is scratch that receives the wrench in the grasp's frame."""
    m = geo.shape[0]
    dX = fpar[FP_DX]
    fc = fpar[FP_FC]
    max_it = ipar[IP_MAXIT]
    extrapolate = ipar[IP_EXTRAP] != 0
    analytic = ipar[IP_WEIGHTING] != 0
    exponent = ipar[IP_EXPONENT]
    apply_cmax = ipar[IP_CMAX] != 0
    record = ipar[IP_HISTORY] != 0
    relative = ipar[IP_RELATIVE] != 0

    # the wrench must be finite and below the magnitude limit (checked here so that the
    # fast path pays nothing)
    for c in range(6):
        if not abs(Qo[c]) <= WRENCH_LIMIT:
            info[0] = BAD_WRENCH
            info[1] = 0
            info[2] = math.inf
            info[3] = math.nan
            info[4] = 0.0
            info[5] = math.nan
            for i in range(m):
                margin[i] = -math.inf
                for r in range(3):
                    F[i, r] = math.nan
            return

    # the wrench in the grasp's frame (flrs_core.frame): (Q_f, (Q_m - c x Q_f) / L)
    Q[0], Q[1], Q[2], Q[3], Q[4], Q[5], qbound = frame_wrench(
        rng[RG_CENTER],
        rng[RG_CENTER + 1],
        rng[RG_CENTER + 2],
        rng[RG_LINV],
        Qo[0],
        Qo[1],
        Qo[2],
        Qo[3],
        Qo[4],
        Qo[5],
    )

    # C_max factor: smallest (1 + mu^2)^3 / (2 mu^2)   (convergence_bound)
    factor = math.inf
    for i in range(m):
        mu = geo[i, GEO_MU]
        a = 1.0 + mu * mu
        v = a * a * a / (2.0 * mu * mu)
        if v < factor:
            factor = v

    # step 1: F = M Q, then one refinement step F += M (Q - W F)
    # (transitional_start_forces, eq. 5.2, A.1)
    for i in range(m):
        for r in range(3):
            acc = 0.0
            for c in range(6):
                acc += geo[i, GEO_START + 6 * r + c] * Q[c]
            F[i, r] = acc
    r0 = Q[0]
    r1 = Q[1]
    r2 = Q[2]
    r3 = Q[3]
    r4 = Q[4]
    r5 = Q[5]
    for i in range(m):
        px, py, pz = _position(geo, i)
        r0, r1, r2, r3, r4, r5 = sub_contact_wrench(
            r0, r1, r2, r3, r4, r5, px, py, pz, F[i, 0], F[i, 1], F[i, 2]
        )
    for i in range(m):
        for r in range(3):
            b = GEO_START + 6 * r
            F[i, r] = F[i, r] + (
                geo[i, b] * r0
                + geo[i, b + 1] * r1
                + geo[i, b + 2] * r2
                + geo[i, b + 3] * r3
                + geo[i, b + 4] * r4
                + geo[i, b + 5] * r5
            )

    qn = _norm6(Q[0], Q[1], Q[2], Q[3], Q[4], Q[5])
    if relative:  # relative_offset=True: dX [N per N of ||Q||], moments over d, see api
        ms = rng[RG_MSCALE]
        dX = dX * _norm6(Q[0], Q[1], Q[2], Q[3] * ms, Q[4] * ms, Q[5] * ms)

    status = -1
    cmax = math.nan
    t = 0
    prev1 = -1
    prev2 = -1

    # is Q in the range of W_e at all?  (increments are internal forces: W F never
    # changes, so a wrench outside the range can never be reached)   (range_certificate)
    outside = _outside_fraction(Q, rng)
    if outside > RANGE_RTOL and ipar[IP_NO_RANGE] == 0:
        status = WRENCH_NOT_IN_RANGE
        if record:
            for i in range(m):
                for r in range(3):
                    hF[0, i, r] = F[i, r]
                    hE[0, i, r] = 0.0

    while status < 0:
        # steps 2-3: outside test and errors   (contact_errors)
        any_out = False
        emax = 0.0
        for i in range(m):
            err[i, 0] = 0.0
            err[i, 1] = 0.0
            err[i, 2] = 0.0
            s = geo[i, GEO_S]
            if s == 0.0:
                continue
            if geo[i, GEO_BIDIR] != 0.0:
                if geo[i, GEO_HI] < math.inf and _bounded_bidir_error(F, geo, i, err, s * dX):
                    any_out = True
                    en = _norm3(err[i, 0], err[i, 1], err[i, 2])
                    if en > emax:
                        emax = en
                continue
            if geo[i, GEO_LO] != 0.0 or geo[i, GEO_HI] < math.inf:
                if _bounded_error(F, geo, i, err, s * dX, s * fc):
                    any_out = True
                    en = _norm3(err[i, 0], err[i, 1], err[i, 2])
                    if en > emax:
                        emax = en
                continue
            mu = geo[i, GEO_MU]
            nx = geo[i, GEO_NORMAL]
            ny = geo[i, GEO_NORMAL + 1]
            nz = geo[i, GEO_NORMAL + 2]
            off = s * fc
            gx = F[i, 0] - off * nx
            gy = F[i, 1] - off * ny
            gz = F[i, 2] - off * nz
            eta = 1.0 / math.sqrt(1.0 + mu * mu)
            check = -(nx * gx + ny * gy + nz * gz) + eta * _norm3(gx, gy, gz)
            if check > 0.0:  # cone_violation > 0
                any_out = True
                fx, fy, fz = _to_local(geo, i, F)
                # convergence_cone_error_local (eqs. 4.1-4.3, 6.1-6.5)
                cdx = s * (dX + fc)
                rho = _norm3(fy, fz, 0.0)
                if rho > 0.0:  # cos, sin of theta = atan2(fz, fy), eq. 4.3
                    ct = fy / rho
                    st = fz / rho
                else:
                    ct = 1.0
                    st = 0.0
                dx = (fx + mu * rho + mu * mu * cdx) / (1.0 + mu * mu)
                if not dx >= cdx:
                    dx = cdx
                ex = dx - fx
                ey = (dx - cdx) * mu * ct - fy
                ez = (dx - cdx) * mu * st - fz
                # to_object: T @ e_local
                for r in range(3):
                    err[i, r] = (
                        geo[i, GEO_FRAME + 3 * r] * ex
                        + geo[i, GEO_FRAME + 3 * r + 1] * ey
                        + geo[i, GEO_FRAME + 3 * r + 2] * ez
                    )
                en = _norm3(err[i, 0], err[i, 1], err[i, 2])
                if en > emax:
                    emax = en
        if record:
            for i in range(m):
                for r in range(3):
                    hF[t, i, r] = F[i, r]
                    hE[t, i, r] = err[i, r]
        if not any_out:
            status = CONVERGED
            break
        if t >= max_it:
            status = MAX_ITERATIONS
            break

        # step 4: er_dot and normalization   (error_dot_products, normalize_error_dots)
        cdot = 0.0
        for i in range(m):
            for j in range(m):
                v = (
                    geo[i, GEO_E + 3 * j] * err[i, 0]
                    + geo[i, GEO_E + 3 * j + 1] * err[i, 1]
                    + geo[i, GEO_E + 3 * j + 2] * err[i, 2]
                ) * geo[j, GEO_S]
                erd[i, j] = v
                if abs(v) > cdot:
                    cdot = abs(v)
        if not cdot > ER_DOT_NOISE * emax:
            status = NO_ERROR_REDUCTION
            break
        for i in range(m):
            for j in range(m):
                erd[i, j] = erd[i, j] / cdot

        # step 5: pair weights (fuzzy_pair_weights / analytic_pair_weights), times s_i s_j
        for i in range(m):
            w[i, i] = 0.0
            for j in range(i + 1, m):
                if analytic:
                    x = (erd[i, j] + erd[j, i]) * 0.5
                    val = x
                    for _ in range(exponent - 1):
                        val *= x
                else:
                    val = _sugeno(erd[i, j], erd[j, i], fpar, strength)
                if abs(val) <= WEIGHT_NOISE:
                    val = 0.0
                val = val * geo[i, GEO_S] * geo[j, GEO_S]
                w[i, j] = val
                w[j, i] = val

        # step 6: internal force increment   (internal_force_increment, eq. 4.5, A.4)
        for i in range(m):
            dF[i, 0] = 0.0
            dF[i, 1] = 0.0
            dF[i, 2] = 0.0
        for i in range(m):
            for j in range(i + 1, m):
                val = w[i, j]
                for r in range(3):
                    dF[i, r] += val * geo[i, GEO_E + 3 * j + r]
                    dF[j, r] += val * geo[j, GEO_E + 3 * i + r]

        # step 7: controlling contact and step   (controlling_contact, eqs. 5.54, 6.7)
        best = 0.0
        L = -1
        for i in range(m):
            v = dF[i, 0] * err[i, 0] + dF[i, 1] * err[i, 1] + dF[i, 2] * err[i, 2]
            if v > best + TIE_RTOL * best:  # best >= 0; ties go to the first index
                best = v
                L = i
        if L < 0:
            status = NO_CONTROLLING_CONTACT
            break
        extr = extrapolate and (t + 1) >= 4 and L == prev1 and L == prev2
        dfe = dF[L, 0] * err[L, 0] + dF[L, 1] * err[L, 1] + dF[L, 2] * err[L, 2]
        if extr:
            ee = err[L, 0] * err[L, 0] + err[L, 1] * err[L, 1] + err[L, 2] * err[L, 2]
            k = ee / dfe
        else:
            dd = dF[L, 0] * dF[L, 0] + dF[L, 1] * dF[L, 1] + dF[L, 2] * dF[L, 2]
            k = dfe / dd

        # C_max, eq. 5.52 as f_sol.m (times C_dot)   (convergence_bound)
        num = 0.0
        for i in range(m):
            for j in range(i + 1, m):
                num += w[i, j] * erd[i, j] + w[j, i] * erd[j, i]
        den = 0.0
        for i in range(m):
            row = 0.0
            for j in range(m):
                row += w[i, j]
            den += row * row
        if den == 0.0:
            cmax = math.inf
        else:
            cmax = cdot * factor * num / den
        if apply_cmax and cmax > 0.0 and k > cmax:
            k = cmax

        # F += k dF
        finite = math.isfinite(k)
        for i in range(m):
            for r in range(3):
                F[i, r] += k * dF[i, r]
                if not math.isfinite(F[i, r]):
                    finite = False
        if record:
            for i in range(m):
                for j in range(m):
                    hW[t, i, j] = w[i, j]
            hS[t, HS_L] = L
            hS[t, HS_K] = k
            hS[t, HS_CMAX] = cmax
            hS[t, HS_EXTRAP] = 1.0 if extr else 0.0
        prev2 = prev1
        prev1 = L
        t += 1
        if not finite:
            status = NON_FINITE
            break

    residual = _residual(Q, geo, F)
    valid = _certify(Q, geo, F, qn, residual, margin, qbound)
    if status == CONVERGED and not valid:
        status = NOT_CERTIFIED
    info[0] = status
    info[1] = t
    info[2] = residual
    info[3] = cmax
    info[4] = 1.0 if valid else 0.0
    info[5] = outside


@njit(cache=True, inline="always", error_model="numpy")
def _bounded_error(F, geo, i, err, margin, apex):
    """Steps 2-3 for a cone contact with normal force bounds (flrs.contact_errors with
    bound_violation, bounded_convergence_margin, admissible_region_error_local): writes
    err[i] (object frame), returns True iff the contact is outside."""
    mu = geo[i, GEO_MU]
    nx = geo[i, GEO_NORMAL]
    ny = geo[i, GEO_NORMAL + 1]
    nz = geo[i, GEO_NORMAL + 2]
    lo = geo[i, GEO_LO]
    hi = geo[i, GEO_HI]
    gx = F[i, 0] - apex * nx
    gy = F[i, 1] - apex * ny
    gz = F[i, 2] - apex * nz
    eta = 1.0 / math.sqrt(1.0 + mu * mu)
    check = -(nx * gx + ny * gy + nz * gz) + eta * _norm3(gx, gy, gz)
    fn = nx * F[i, 0] + ny * F[i, 1] + nz * F[i, 2]
    if not (check > 0.0 or max(lo - fn, fn - hi) > 0.0):
        return False
    u = max(0.0, min(margin, (hi - max(lo, apex)) * 0.25))
    c = apex + u
    floor = lo + u
    ceiling = hi - u
    fx, fy, fz = _to_local(geo, i, F)
    rho = _norm3(fy, fz, 0.0)
    if rho > 0.0:
        ct = fy / rho
        st = fz / rho
    else:
        ct = 1.0
        st = 0.0
    x_lo = max(floor, c)
    if not ceiling >= x_lo:  # empty region
        xt = ceiling
        rt = 0.0
    elif x_lo <= fx and fx <= ceiling and rho <= mu * (fx - c):
        xt = fx
        rt = rho
    else:
        xs = min(max((fx + mu * rho + mu * mu * c) / (1.0 + mu * mu), x_lo), ceiling)
        xt = xs
        rt = mu * (xs - c)
        best = (xt - fx) ** 2 + (rt - rho) ** 2
        rl = min(rho, mu * (x_lo - c))
        d = (x_lo - fx) ** 2 + (rl - rho) ** 2
        if d < best:
            xt = x_lo
            rt = rl
            best = d
        if ceiling < math.inf:
            rc = min(rho, mu * (ceiling - c))
            d = (ceiling - fx) ** 2 + (rc - rho) ** 2
            if d < best:
                xt = ceiling
                rt = rc
    ex = xt - fx
    ey = rt * ct - fy
    ez = rt * st - fz
    for r in range(3):
        err[i, r] = (
            geo[i, GEO_FRAME + 3 * r] * ex
            + geo[i, GEO_FRAME + 3 * r + 1] * ey
            + geo[i, GEO_FRAME + 3 * r + 2] * ez
        )
    return True


@njit(cache=True, inline="always", error_model="numpy")
def _bounded_bidir_error(F, geo, i, err, margin):
    """Steps 2-3 for a bi-directional contact with a ceiling (flrs.bounded_magnitude_error):
    writes err[i], returns True iff ``||f_i|| > hi_i``."""
    hi = geo[i, GEO_HI]
    fnorm = _norm3(F[i, 0], F[i, 1], F[i, 2])
    if not fnorm - hi > 0.0:
        return False
    u = max(0.0, min(margin, hi * 0.25))
    ceiling = hi - u
    if fnorm <= ceiling:
        for r in range(3):
            err[i, r] = 0.0
        return True
    for r in range(3):
        err[i, r] = F[i, r] * (ceiling / fnorm) - F[i, r]
    return True


@njit(cache=True, error_model="numpy")
def _certify(Q, geo, F, qn, residual, margin, qbound):
    """result.certify's criteria, for speed: fills ``margin`` (m,), returns validity.

    In the grasp's frame (``Q`` and ``geo``'s positions are there, ``qn = ||Q||``):
    ``scale = max(||F||, ||Q||, tiny)``; valid iff scale and residual are finite,
    ``residual + bound <= WRENCH_RTOL scale`` (``bound`` the rounding bound of
    :func:`flrs_core.result.residual_rounding_bound`, ``qbound`` that of Q's
    transformation included), every margin ``>= -CONE_ATOL scale`` (NaN fails),
    every engaged contact's normal force within ``[lo_i, hi_i]`` to ``CONE_ATOL scale``
    (its force magnitude below ``hi_i`` for a bi-directional one) and every disengaged
    contact carries at most ``CONE_ATOL scale``.  A scale that
    overflows (``||F|| > 1.8e308``) is refused: with ``scale = inf`` every comparison
    would pass.
    """
    m = geo.shape[0]
    fnorm = _norm_forces(F)
    scale = max(fnorm, qn, TINY)
    # rounding bound of the computed residual (residual_rounding_bound)
    bound = abs(Q[0]) + abs(Q[1]) + abs(Q[2]) + abs(Q[3]) + abs(Q[4]) + abs(Q[5])
    for i in range(m):
        pinf = max(abs(geo[i, GEO_POS]), max(abs(geo[i, GEO_POS + 1]), abs(geo[i, GEO_POS + 2])))
        bound += (abs(F[i, 0]) + abs(F[i, 1]) + abs(F[i, 2])) * (1.0 + 2.0 * pinf)
    bound = bound * ((2 * m + 4) * EPS) + qbound
    valid = (
        math.isfinite(scale)
        and math.isfinite(residual)
        and math.isfinite(bound)
        and residual + bound <= WRENCH_RTOL * scale
    )
    for i in range(m):
        nx = geo[i, GEO_NORMAL]
        ny = geo[i, GEO_NORMAL + 1]
        nz = geo[i, GEO_NORMAL + 2]
        fn = F[i, 0] * nx + F[i, 1] * ny + F[i, 2] * nz
        tx = F[i, 0] - fn * nx
        ty = F[i, 1] - fn * ny
        tz = F[i, 2] - fn * nz
        if geo[i, GEO_BIDIR] != 0.0:
            margin[i] = math.inf
        else:
            margin[i] = geo[i, GEO_MU] * fn - _norm3(tx, ty, tz)
        if not margin[i] >= -CONE_ATOL * scale:
            valid = False
        if geo[i, GEO_S] == 0.0:
            if not _norm3(F[i, 0], F[i, 1], F[i, 2]) <= CONE_ATOL * scale:
                valid = False
        else:  # normal force bounds (flrs.bound_violation), to the cone's standard; the
            # margin is result.friction_margin's: the smallest slack, cone or bound
            lo = geo[i, GEO_LO]
            hi = geo[i, GEO_HI]
            if geo[i, GEO_BIDIR] != 0.0:
                if hi < math.inf:
                    v = hi - _norm3(F[i, 0], F[i, 1], F[i, 2])
                    if v < margin[i]:
                        margin[i] = v
                    if not v >= -CONE_ATOL * scale:
                        valid = False
            else:
                if lo > 0.0:
                    v = fn - lo
                    if v < margin[i]:
                        margin[i] = v
                    if not v >= -CONE_ATOL * scale:
                        valid = False
                if hi < math.inf:
                    v = hi - fn
                    if v < margin[i]:
                        margin[i] = v
                    if not v >= -CONE_ATOL * scale:
                        valid = False
    return valid


@njit(cache=True, inline="always", error_model="numpy")
def _outside_fraction(Q, rng):
    """``||N Q|| / ||Q||`` (Q in the grasp's frame, N the projector of ``rng``): the
    fraction of Q outside range(W''_e) (range_certificate)."""
    if rng[RG_K] == 0.0:
        return 0.0
    qn = _norm6(Q[0], Q[1], Q[2], Q[3], Q[4], Q[5])
    if not qn > 0.0:
        return 0.0
    z0 = 0.0
    z1 = 0.0
    z2 = 0.0
    z3 = 0.0
    z4 = 0.0
    z5 = 0.0
    for c in range(6):
        z0 += rng[RG_PNULL + c] * Q[c]
        z1 += rng[RG_PNULL + 6 + c] * Q[c]
        z2 += rng[RG_PNULL + 12 + c] * Q[c]
        z3 += rng[RG_PNULL + 18 + c] * Q[c]
        z4 += rng[RG_PNULL + 24 + c] * Q[c]
        z5 += rng[RG_PNULL + 30 + c] * Q[c]
    return _norm6(z0, z1, z2, z3, z4, z5) / qn


@njit(cache=True, inline="always", error_model="numpy")
def _position(geo, i):
    """The position ``p_i`` (3,) [m, object frame] of contact ``i`` of ``geo``."""
    return geo[i, GEO_POS], geo[i, GEO_POS + 1], geo[i, GEO_POS + 2]


@njit(cache=True, inline="always", error_model="numpy")
def _residual(Q, geo, F):
    """||W F - Q|| with W F = (sum f_i, sum p_i x f_i)   (result.wrench_residual)."""
    m = geo.shape[0]
    r0 = -Q[0]
    r1 = -Q[1]
    r2 = -Q[2]
    r3 = -Q[3]
    r4 = -Q[4]
    r5 = -Q[5]
    for i in range(m):
        px, py, pz = _position(geo, i)
        r0, r1, r2, r3, r4, r5 = add_contact_wrench(
            r0, r1, r2, r3, r4, r5, px, py, pz, F[i, 0], F[i, 1], F[i, 2]
        )
    return _norm6(r0, r1, r2, r3, r4, r5)


@njit(cache=True, inline="always", error_model="numpy")
def _norm6(r0, r1, r2, r3, r4, r5):
    """Euclidean norm of 6 numbers without underflow or overflow (see :func:`_norm3`)."""
    s = r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3 + r4 * r4 + r5 * r5
    if s > SQ_LOW and s < SQ_HIGH:
        return math.sqrt(s)
    a = max(max(abs(r0), abs(r1)), max(max(abs(r2), abs(r3)), max(abs(r4), abs(r5))))
    if not (a > 0.0 and a < math.inf):
        return math.sqrt(s)
    return a * math.sqrt(
        (r0 / a) ** 2
        + (r1 / a) ** 2
        + (r2 / a) ** 2
        + (r3 / a) ** 2
        + (r4 / a) ** 2
        + (r5 / a) ** 2
    )


@njit(cache=True, inline="always", error_model="numpy")
def _norm_forces(F):
    acc = 0.0
    for i in range(F.shape[0]):
        for r in range(3):
            acc += F[i, r] * F[i, r]
    if acc > SQ_LOW and acc < SQ_HIGH:
        return math.sqrt(acc)
    a = 0.0
    for i in range(F.shape[0]):
        for r in range(3):
            a = max(a, abs(F[i, r]))
    if not (a > 0.0 and a < math.inf):
        return math.sqrt(acc)
    acc = 0.0
    for i in range(F.shape[0]):
        for r in range(3):
            acc += (F[i, r] / a) ** 2
    return a * math.sqrt(acc)


@njit(cache=True, inline="always", error_model="numpy")
def flrs_scratch(m):
    """The scratch arrays of :func:`_flrs_core` for ``m`` contacts: ``(err (m, 3), dF
    (m, 3), erd (m, m), w (m, m), strength (7,), Q (6,))``."""
    return (
        np.empty((m, 3)),
        np.empty((m, 3)),
        np.empty((m, m)),
        np.empty((m, m)),
        np.empty(7),
        np.empty(6),
    )


@njit(cache=True, error_model="numpy")
def flrs_solve(Q, geo, rng, fpar, ipar, hF, hE, hW, hS):
    """One wrench: returns (forces (m, 3), margins (m,), info (INFO_SIZE,)).

    ``hF``, ``hE`` (K+1, m, 3), ``hW`` (K, m, m), ``hS`` (K, 4) receive the history when
    ``ipar[IP_HISTORY]`` is set (K = max iterations); otherwise they are untouched.
    """
    m = geo.shape[0]
    F = np.empty((m, 3))
    err, dF, erd, w, strength, Qn = flrs_scratch(m)
    margin = np.empty(m)
    info = np.empty(INFO_SIZE)
    _flrs_core(
        Q,
        geo,
        rng,
        fpar,
        ipar,
        F,
        err,
        dF,
        erd,
        w,
        strength,
        margin,
        info,
        hF,
        hE,
        hW,
        hS,
        Qn,
    )
    return F, margin, info


@njit(cache=True, error_model="numpy")
def flrs_batch(Qs, geo, rng, fpar, ipar, hF, hE, hW, hS):
    """k wrenches Qs (k, 6) through the same kernel; scratch allocated once.

    Returns (forces (k, m, 3), margins (k, m), info (k, INFO_SIZE)).  ``ipar`` must not
    ask for history (the caller refuses it).
    """
    k = Qs.shape[0]
    m = geo.shape[0]
    Fs = np.empty((k, m, 3))
    margins = np.empty((k, m))
    infos = np.empty((k, INFO_SIZE))
    err, dF, erd, w, strength, Qn = flrs_scratch(m)
    for b in range(k):
        _flrs_core(
            Qs[b],
            geo,
            rng,
            fpar,
            ipar,
            Fs[b],
            err,
            dF,
            erd,
            w,
            strength,
            margins[b],
            infos[b],
            hF,
            hE,
            hW,
            hS,
            Qn,
        )
    return Fs, margins, infos


# --------------------------------------------------------------------------------------
# per-grasp set-up: geo and rng of one grasp in one compiled call
# --------------------------------------------------------------------------------------
@njit(cache=True, inline="always", error_model="numpy")
def _contact_frame(nx, ny, nz):
    """Frame ``T = [n t1 t2]`` of the unit normal n, as ``cf_ini.m``
    (:func:`flrs_core.grasp.contact_frame`, the same arithmetic): ``t1 = n x e_a / |n x e_a|``
    for the object axis a of the largest norm (the last one on ties within 1e-15),
    ``t2 = t1 x n`` normalized.  Returns the 9 entries row-major."""
    c0x, c0y, c0z = 0.0, nz, -ny  # n x e_x
    c1x, c1y, c1z = -nz, 0.0, nx  # n x e_y
    c2x, c2y, c2z = ny, -nx, 0.0  # n x e_z
    r0 = math.sqrt(c0x * c0x + c0y * c0y + c0z * c0z)
    r1 = math.sqrt(c1x * c1x + c1y * c1y + c1z * c1z)
    r2 = math.sqrt(c2x * c2x + c2y * c2y + c2z * c2z)
    near = max(r0, max(r1, r2)) - 1e-15
    if r2 >= near:
        ax, ay, az = c2x / r2, c2y / r2, c2z / r2
    elif r1 >= near:
        ax, ay, az = c1x / r1, c1y / r1, c1z / r1
    else:
        ax, ay, az = c0x / r0, c0y / r0, c0z / r0
    bx = ay * nz - az * ny
    by = az * nx - ax * nz
    bz = ax * ny - ay * nx
    rb = math.sqrt(bx * bx + by * by + bz * bz)
    bx /= rb
    by /= rb
    bz /= rb
    return nx, ax, bx, ny, ay, by, nz, az, bz


#: The start map comes from a Cholesky factor of ``G = W''_w W''_w^T`` where
#: ``lambda_min(G) >= START_DIRECT lambda_max(G)`` is proved (``cond(G) <= 100``), so that
#: the normal equations' error, about ``cond(G) eps``, stays near 1e-14 of the map
#: (``docs/design.md``, "FLRS on a new grasp": the bound and the measurements).  Otherwise
#: the SVD pseudoinverse, as before.
START_DIRECT = 1e-2


@njit(cache=True, error_model="numpy")
def _gram_geo(Pn, s):
    """The exact kernel's geometry layout (``GEO_COLUMNS``) of point contacts at the
    positions ``Pn`` (m, 3) of the grasp's frame: what :func:`_weighted_gram` and the
    range test read (positions; kind ``CONTACT_OFF`` where ``s_i = 0``, else
    ``CONTACT_CONE``; no torsion).  Returns ``(geo, n)``, ``n`` the engaged contacts."""
    m = Pn.shape[0]
    geo = np.zeros((m, GEO_COLUMNS))
    n = 0
    for i in range(m):
        geo[i, 0] = Pn[i, 0]
        geo[i, 1] = Pn[i, 1]
        geo[i, 2] = Pn[i, 2]
        geo[i, 7] = CONTACT_OFF if s[i] == 0.0 else CONTACT_CONE
        n += s[i] != 0.0
    return geo, n


@njit(cache=True, error_model="numpy")
def _start_map_by_cholesky(Pn, s, M):
    """Eq. A.1's ``M = S (W''_s)#`` (3m, 6) into ``M`` (zeros on entry) through the
    normal equations, where they are proved accurate; False (``M`` untouched) elsewhere.

    With ``w_i = (s_i / s_max)^2`` and ``G = sum_i w_i W''_i W''_i^T`` (6, 6,
    :func:`_weighted_gram`), ``W''_s W''_s^T = s_max^2 G``; when ``W''_s`` has rank 6,
    ``(W''_s)# = W''_s^T (W''_s W''_s^T)^-1``, so contact i's rows are ``w_i W''_i^T
    G^-1`` (``W''_i^T = [I, -[p_i]x]``, eq. 2.13).  ``G^-1`` comes from a Cholesky
    factor (:func:`_inverse_where_proved`), only where ``cond(G) <= 1 / START_DIRECT``
    is proved; a disengaged contact's rows stay exactly zero.
    """
    m = Pn.shape[0]
    smax = 0.0
    for i in range(m):
        smax = max(smax, s[i])
    geo, _ = _gram_geo(Pn, s)
    w = np.zeros(m)
    for i in range(m):
        w[i] = (s[i] / smax) ** 2
    H = np.empty((6, 6))
    if not _inverse_where_proved(_weighted_gram(geo, w), START_DIRECT, m, H):
        return False
    for i in range(m):
        wi = w[i]
        if s[i] == 0.0:
            continue
        px, py, pz = Pn[i, 0], Pn[i, 1], Pn[i, 2]
        r = 3 * i
        for c in range(6):
            # rows of W''_i^T G^-1: G^-1[0:3] + G^-1[3:6] x p_i
            h0, h1, h2 = H[3, c], H[4, c], H[5, c]
            M[r, c] = wi * (H[0, c] + (h1 * pz - h2 * py))
            M[r + 1, c] = wi * (H[1, c] + (h2 * px - h0 * pz))
            M[r + 2, c] = wi * (H[2, c] + (h0 * py - h1 * px))
    return True


@njit(cache=True, error_model="numpy")
def _start_map_by_svd(Pn, s, M):
    """Eq. A.1's ``M = S (W''_s)#`` (3m, 6) into ``M`` (zeros on entry) by the SVD
    pseudoinverse, with numpy's cut-off (singular values above 1e-15 of the largest):
    every grasp, rank-deficient ones included; a disengaged contact's rows stay zero."""
    m = Pn.shape[0]
    Ws = np.zeros((6, 3 * m))
    for i in range(m):
        si = s[i]
        px, py, pz = Pn[i, 0], Pn[i, 1], Pn[i, 2]
        c = 3 * i
        Ws[0, c] = Ws[1, c + 1] = Ws[2, c + 2] = si
        Ws[3, c + 1], Ws[3, c + 2] = -pz * si, py * si
        Ws[4, c], Ws[4, c + 2] = pz * si, -px * si
        Ws[5, c], Ws[5, c + 1] = -py * si, px * si
    X = np.linalg.pinv(Ws)
    for i in range(m):
        si = s[i]
        for r in range(3):
            for c in range(6):
                M[3 * i + r, c] = 0.0 if si == 0.0 else si * X[3 * i + r, c]


@njit(cache=True, error_model="numpy")
def _start_map(Pn, s):
    """``M = S (W''_s)#`` (3m, 6), eq. A.1 (:func:`flrs_core.flrs.transitional_start_map`):
    ``W''_s = W'' S`` the grasp matrix of the grasp's frame times ``S = diag(s_i I3)``;
    :func:`_start_map_by_cholesky` where it is proved accurate, else
    :func:`_start_map_by_svd`.  Rows of a disengaged contact exactly zero."""
    m = Pn.shape[0]
    M = np.zeros((3 * m, 6))
    on = False
    for i in range(m):
        on = on or s[i] > 0.0
    if on and not _start_map_by_cholesky(Pn, s, M):
        _start_map_by_svd(Pn, s, M)
    return M


@njit(cache=True, error_model="numpy")
def _range_projector(P, N, mu, s, bidirectional, Pn, size):
    """The exact solver's projector onto the complement of ``range(W''_e)`` (6, 6): zero
    when its Gram test proves rank 6, else its SVD's
    (:func:`flrs_core._grasp_kernel.grasp_tables`), so that both solvers make one range
    decision (:func:`flrs_core.flrs.range_certificate`)."""
    dgeo, n = _gram_geo(Pn, s)
    if n > 0 and _full_rank_by_gram(dgeo):
        return np.zeros((6, 6))
    return grasp_tables(P, N, mu, s, bidirectional, size)[2]


@njit(cache=True, error_model="numpy")
def flrs_tables(P, N, mu, s, bidirectional, lo, hi, size):
    """The FLRS kernel inputs of one grasp: ``(geo, rng)`` in the layout of this module.

    ``P`` (m, 3) positions [m], ``N`` (m, 3) unit inward normals (object frame), ``mu``,
    ``s`` (m,) friction and engagement, ``bidirectional`` (m,) bool, ``lo``, ``hi`` (m,)
    normal force bounds [N] (0 and inf: none), ``size`` the grasp's size [m].  The
    grasp's frame is :func:`flrs_core._frame_kernel.frame_tables`'s (:attr:`Grasp.frame`),
    the contact frames ``cf_ini.m``'s, the pair directions ``e_ij = (p_j - p_i) / |p_j -
    p_i|`` ``gf_ini.m``'s (eqs. 2.27-2.29), the start map eq. A.1's.
    """
    m = P.shape[0]
    center, length, Pn, d = frame_tables(P, s, size)
    M = _start_map(Pn, s)
    pnull = _range_projector(P, N, mu, s, bidirectional, Pn, size)
    geo = np.empty((m, GEO_E + 3 * m))
    for i in range(m):
        nx, ny, nz = N[i, 0], N[i, 1], N[i, 2]
        for k in range(3):
            geo[i, GEO_POS + k] = Pn[i, k]
        geo[i, GEO_NORMAL] = nx
        geo[i, GEO_NORMAL + 1] = ny
        geo[i, GEO_NORMAL + 2] = nz
        T = _contact_frame(nx, ny, nz)
        for k in range(9):
            geo[i, GEO_FRAME + k] = T[k]
        geo[i, GEO_MU] = mu[i]
        geo[i, GEO_S] = s[i]
        geo[i, GEO_BIDIR] = 1.0 if bidirectional[i] else 0.0
        for r in range(3):
            for c in range(6):
                geo[i, GEO_START + 6 * r + c] = M[3 * i + r, c]
        geo[i, GEO_LO] = lo[i]
        geo[i, GEO_HI] = hi[i]
        for j in range(m):
            b = GEO_E + 3 * j
            if j == i:
                geo[i, b] = geo[i, b + 1] = geo[i, b + 2] = 0.0
                continue
            dx = P[j, 0] - P[i, 0]
            dy = P[j, 1] - P[i, 1]
            dz = P[j, 2] - P[i, 2]
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            geo[i, b] = dx / dist
            geo[i, b + 1] = dy / dist
            geo[i, b + 2] = dz / dist
    rng = np.zeros(RG_SIZE)
    for k in range(3):
        rng[RG_CENTER + k] = center[k]
    rng[RG_L] = length
    rng[RG_LINV] = 1.0 / length
    rng[RG_MSCALE] = length / d
    nonzero = False
    for a in range(6):
        for b in range(6):
            rng[RG_PNULL + 6 * a + b] = pnull[a, b]
            nonzero = nonzero or pnull[a, b] != 0.0
    rng[RG_K] = 1.0 if nonzero else 0.0
    return geo, rng


@njit(cache=True, error_model="numpy")
def flrs_new_grasp(buf, bidirectional, lo, hi, size, Q, fpar, ipar, hF, hE, hW, hS):
    """A new grasp's first solve in one compiled call: :func:`flrs_tables` then
    :func:`flrs_solve` of the wrench ``Q`` (6,) (object frame), the very functions the
    two-call path runs, so the answer is theirs bit for bit.  ``buf`` (8 m,) the grasp's
    one array (:func:`flrs_core._grasp_kernel.grasp_buffer`: positions, unit normals,
    friction, engagement), the other inputs as theirs.

    Returns one array (numba boxes each returned array, about a microsecond each), laid
    out as :func:`new_grasp_parts` reads it: the grasp's kernel inputs ``geo``, ``rng``
    (kept for its later solves), then the solve's forces (m, 3), margins (m,) and info
    (INFO_SIZE,).
    """
    m = bidirectional.shape[0]
    P, N, mu, s = buffer_parts(buf, m)
    geo, rng = flrs_tables(P, N, mu, s, bidirectional, lo, hi, size)
    F, margin, info = flrs_solve(Q, geo, rng, fpar, ipar, hF, hE, hW, hS)
    a, b, c, d = _new_grasp_offsets(m)
    out = np.empty(d + INFO_SIZE)
    out[:a] = geo.ravel()
    out[a:b] = rng
    out[b:c] = F.ravel()
    out[c:d] = margin
    out[d:] = info
    return out


@njit(cache=True, error_model="numpy", inline="always")
def _new_grasp_offsets(m):
    """Where :func:`flrs_new_grasp`'s array keeps ``rng``, forces, margins and info: the
    ends of ``geo`` (m (GEO_E + 3 m)), ``rng``, forces and margins.  (Python reads it as
    ``_new_grasp_offsets.py_func``: the same function, no compiled call.)"""
    a = m * (GEO_E + 3 * m)
    return a, a + RG_SIZE, a + RG_SIZE + 3 * m, a + RG_SIZE + 4 * m


def new_grasp_parts(out, m):
    """``(geo, rng, forces, margins, info)``: views of :func:`flrs_new_grasp`'s array for
    ``m`` contacts, shaped as :func:`flrs_tables` and :func:`flrs_solve` return them."""
    a, b, c, d = _new_grasp_offsets.py_func(m)
    return (
        out[:a].reshape(m, GEO_E + 3 * m),
        out[a:b],
        out[b:c].reshape(m, 3),
        out[c:d],
        out[d:],
    )

"""The exact solver's compiled per-grasp preparation, so that contacts that move every
tick cost tens of microseconds, not hundreds.

- :func:`accept_grasp`, :func:`grasp_buffer`: the fast acceptance pass of
  :class:`flrs_core.Grasp` and the one array a grasp holds.
- :func:`model_tables` (:func:`grasp_tables` for point contacts without bounds): the
  geometry table, the inverse weights (:func:`inverse_weights`), the range split of W
  (with the rank-6 proof :func:`_full_rank_by_gram`) and the packed model
  (:func:`pack_model`, laid out as :mod:`flrs_core._model_layout` says) of one grasp.
- :func:`exact_setup`: the packed model and its first page of result slots from a
  grasp's array, what :func:`flrs_core.exact.kernel_inputs` needs of a new grasp (one
  array back: numba boxes every returned array, about a microsecond each, so both
  set-ups of a new grasp return one; ``docs/design.md``, "A new grasp in one array");
  :func:`exact_tables`, the same with every table as its own array (the range basis
  for Clarabel).
- :func:`nearby_grasp`: whether a Solver's warm start carries over to a new grasp
  (:meth:`flrs_core.Solver.update`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba import types as nb_types

from . import _model_layout as layout
from . import _numba_cache  # noqa: F401  (its cache locator, before the first @njit)
from ._frame_kernel import EPS, frame_tables_into
from .constants import (
    CERTIFICATE_TOL,
    COINCIDENT_TOLERANCE,
    CONE_ATOL,
    MAGNITUDE_LIMIT,
    RANK_RTOL,
    WARM_KEEP_ANGLE,
    WARM_KEEP_MOVE,
    WRENCH_RTOL,
)

__all__ = [
    "accept_grasp",
    "accept_grasp_into",
    "grasp_buffer",
    "inverse_weights",
    "inverse_weights_into",
    "grasp_tables",
    "model_tables",
    "model_tables_into",
    "tables_workspace",
    "exact_tables",
    "exact_setup",
    "pack_model",
    "nearby_grasp",
]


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
    winv = np.empty(s.shape[0])
    inverse_weights_into(s, weights, kind, winv)
    return winv


@njit(cache=True, error_model="numpy")
def inverse_weights_into(s, weights, kind, winv):
    """:func:`inverse_weights` written into ``winv`` (m,)."""
    m = s.shape[0]
    winv[:] = 0.0
    smax = 0.0
    wmin = math.inf
    for i in range(m):
        if kind[i] != layout.CONTACT_OFF:
            smax = max(smax, s[i])
            wmin = min(wmin, weights[i])
    if smax == 0.0:
        return
    rmax = 0.0
    for i in range(m):
        if kind[i] != layout.CONTACT_OFF:
            winv[i] = (s[i] / smax) ** 2 / (weights[i] / wmin)
            rmax = max(rmax, winv[i])
    if rmax >= TINY:
        for i in range(m):
            if kind[i] != layout.CONTACT_OFF:
                winv[i] = max(winv[i] / rmax, TINY)
        return
    # Every ratio underflowed (engagements ~1e-200 with weights spanning 1e300): the
    # same ratios from their logarithms, the largest again scaled to 1.
    lmax = -math.inf
    for i in range(m):
        if kind[i] != layout.CONTACT_OFF:
            winv[i] = 2.0 * (math.log(s[i]) - math.log(smax)) - (
                math.log(weights[i]) - math.log(wmin)
            )
            lmax = max(lmax, winv[i])
    for i in range(m):
        if kind[i] != layout.CONTACT_OFF:
            winv[i] = max(math.exp(winv[i] - lmax), TINY)
    return


#: accept_grasp is stricter than Grasp's checks by this relative margin on its two
#: tolerance tests, so that rounding can never make it accept what they refuse.
ACCEPT_MARGIN = 1e-6


@njit(cache=True, error_model="numpy")
def accept_grasp(P, N, mu, s):
    """Fast acceptance of a grasp's numbers: ``(ok, unit normals (m, 3), scale [m])``.

    ``P`` (m, 3) positions [m], ``N`` (m, 3) normals (any length), ``mu`` (m,) friction,
    ``s`` (m,) engagement, all float64, object frame.  ``ok`` is True only when every
    numeric check of :class:`flrs_core.Grasp` passes (finite values, ``|p| <= limit``,
    nonzero normals, ``0 < mu <= limit``, ``0 <= s <= 1``, a finite nonzero size, no two
    contacts within ``COINCIDENT_TOLERANCE`` times the size; ``limit`` is
    ``MAGNITUDE_LIMIT``, both of :mod:`flrs_core.constants`), with ``ACCEPT_MARGIN`` to spare
    on the two relative tests.  When it is False the caller runs the full checks, which
    name the problem; so this function decides nothing on its own.  The unit normals
    are computed as :func:`flrs_core.grasp._unit_rows` computes them.
    """
    m = P.shape[0]
    U = np.empty((m, 3))
    ok, scale = accept_grasp_into(P, N, mu, s, U, np.empty(m))
    return ok, U, scale


@njit(cache=True, error_model="numpy")
def accept_grasp_into(P, N, mu, s, U, big):
    """:func:`accept_grasp` writing the unit normals into ``U`` (m, 3), with ``big``
    (m,) as scratch: ``(ok, scale [m])`` (``U`` is complete only when ``ok``)."""
    m = P.shape[0]
    if m < 2:
        return False, 0.0
    big_all = 0.0
    cx = cy = cz = 0.0
    for i in range(m):
        big[i] = 0.0
        for k in range(3):
            if not (abs(P[i, k]) <= MAGNITUDE_LIMIT and math.isfinite(N[i, k])):  # (NaN: False)
                return False, 0.0
            big[i] = max(big[i], abs(N[i, k]))
        if not (0.0 < mu[i] <= MAGNITUDE_LIMIT and 0.0 <= s[i] <= 1.0) or big[i] == 0.0:
            return False, 0.0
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
            return False, 0.0
        U[i, 0], U[i, 1], U[i, 2] = ux / length, uy / length, uz / length
    cx /= m
    cy /= m
    cz /= m
    scale = 0.0
    for i in range(m):
        dx, dy, dz = P[i, 0] - cx, P[i, 1] - cy, P[i, 2] - cz
        scale = max(scale, math.sqrt(dx * dx + dy * dy + dz * dz))
    if not (0.0 < scale < math.inf):
        return False, 0.0
    dmin = COINCIDENT_TOLERANCE * scale * (1.0 + ACCEPT_MARGIN)
    for i in range(m):
        for j in range(i + 1, m):
            dx, dy, dz = P[i, 0] - P[j, 0], P[i, 1] - P[j, 1], P[i, 2] - P[j, 2]
            if not (math.sqrt(dx * dx + dy * dy + dz * dz) > dmin):
                return False, 0.0
    return True, scale


#: Where a grasp buffer (8 m,) keeps its parts: positions [0, 3m), unit normals
#: [3m, 6m), friction [6m, 7m), engagement [7m, 8m) (multiples of m).
BUF_P, BUF_N, BUF_MU, BUF_S, BUF_LEN = 0, 3, 6, 7, 8


def _grasp_buffer(P, N, mu, mu_all, s, buf):
    """:func:`accept_grasp`, writing a grasp's numbers into one array ``buf``:
    ``(ok, scale)``.  Compiled for one signature by :func:`grasp_buffer`.

    ``P`` (m, 3) positions [m], ``N`` (m, 3) normals (any length), object frame, float64
    of any layout; ``mu`` (m,) friction, or empty for ``mu_all`` at every contact; ``s``
    (m,) engagement, or empty for all 1.  ``buf`` (8 m,), the caller's, receives copies
    of ``P``, the unit normals, ``mu`` and ``s`` at the offsets ``BUF_*`` times m;
    ``scale`` [m] the grasp's size.  ``ok`` as :func:`accept_grasp` (False too for an
    array of another shape, ``buf`` included, or one not 8-byte aligned): when False,
    the caller runs the full checks, which name the problem.
    """
    m = P.shape[0]
    if not (
        P.shape[1] == 3
        and N.shape[0] == m
        and N.shape[1] == 3
        and (mu.shape[0] == 0 or mu.shape[0] == m)
        and (s.shape[0] == 0 or s.shape[0] == m)
        and buf.shape[0] == BUF_LEN * m
        and _aligned(P)
        and _aligned(N)
        and _aligned(mu)
        and _aligned(s)
    ):
        return False, 0.0
    for i in range(m):
        for k in range(3):
            buf[3 * i + k] = P[i, k]
        buf[BUF_MU * m + i] = mu_all if mu.shape[0] == 0 else mu[i]
        buf[BUF_S * m + i] = 1.0 if s.shape[0] == 0 else s[i]
    Pc = buf[: 3 * m].reshape((m, 3))
    ok, U, scale = accept_grasp(Pc, N, buf[BUF_MU * m : BUF_S * m], buf[BUF_S * m :])
    if ok:
        for i in range(m):
            for k in range(3):
                buf[BUF_N * m + 3 * i + k] = U[i, k]
    return ok, scale


@njit(cache=True, error_model="numpy", inline="always")
def _aligned(a):
    """Every element of ``a`` (float64, any layout) on an 8-byte boundary: its start and
    its strides (numba's dispatcher types an unaligned array like an aligned one, and the
    compiled loads assume the alignment)."""
    x = np.int64(a.ctypes.data)
    for k in range(a.ndim):
        x |= a.strides[k]
    return x % 8 == 0


def _grasp_buffer_signature():
    """The one signature of :func:`grasp_buffer`: float64 arrays of any layout, read-only
    or not, for ``P``, ``N``, ``mu`` and ``s``, a float, and a writable C-contiguous
    ``buf``.  Any other dtype, ndim or byte order raises TypeError in numba's dispatcher,
    before the call (the caller then takes the full checks); an unaligned array is typed
    as an aligned one, and refused by the pass itself."""
    f2 = nb_types.Array(nb_types.float64, 2, "A", readonly=True)
    f1 = nb_types.Array(nb_types.float64, 1, "A", readonly=True)
    out = nb_types.Array(nb_types.float64, 1, "C")
    ret = nb_types.Tuple((nb_types.boolean, nb_types.float64))
    return ret(f2, f2, f1, nb_types.float64, f1, out)


#: The explicitly typed entries of this module (listed by ``_numba_cache.dispatchers``).
_COMPILED: list = []


def grasp_buffer():
    """:func:`_grasp_buffer` compiled for :func:`_grasp_buffer_signature` (or loaded from
    numba's disk cache) on the first call of this function, which returns it."""
    if not _COMPILED:
        _COMPILED.append(
            njit(_grasp_buffer_signature(), cache=True, error_model="numpy")(_grasp_buffer)
        )
    return _COMPILED[0]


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
    H = np.empty((6, 6))
    _weighted_gram_into(geo, w, H)
    return H


@njit(cache=True, error_model="numpy")
def _weighted_gram_into(geo, w, H):
    """:func:`_weighted_gram` written into ``H`` (6, 6)."""
    H[:, :] = 0.0
    sw = spx = spy = spz = spp = 0.0
    for i in range(geo.shape[0]):
        if geo[i, 7] == layout.CONTACT_OFF:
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
        kg = geo[i, layout.G_GAMMA]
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


@njit(cache=True, error_model="numpy")
def _cholesky6(A, shift, L):
    """Lower Cholesky factor of ``A - shift I`` (``A`` (6, 6) symmetric, its lower
    triangle read) into the lower triangle of ``L`` (6, 6); False as soon as a pivot is
    not positive (or NaN): then ``L`` is unfinished."""
    for j in range(6):
        d = A[j, j] - shift
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        r = math.sqrt(d)
        L[j, j] = r
        for i in range(j + 1, 6):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / r
    return True


@njit(cache=True, error_model="numpy")
def _eigenvalue_floor_proved(G, ratio, m, L):
    """True only when ``lambda_min(G*) >= ratio * lambda_max(G*)`` is proved, rounding
    included, for the exact Gram matrix ``G*`` of which ``G`` (6, 6) is the value that
    :func:`_weighted_gram` computed over ``m`` contacts (largest weight 1).

    The proof (``docs/design.md``, "Per-grasp tables without LAPACK"): ``err`` bounds
    the rounding of ``G`` and of the factorization in the 2-norm, ``||G||_F + err``
    bounds ``lambda_max(G*)``, and a Cholesky factorization of ``G - s I`` that runs to
    completion with ``s = ratio (||G||_F + err) + err`` shows ``lambda_min(G*) >=
    s - err``.  False means "not proved" (the caller takes the LAPACK path); ``L`` (6, 6)
    is scratch.
    """
    tr = 0.0
    fro = 0.0
    for a in range(6):
        tr += G[a, a]
        for b in range(6):
            fro += G[a, b] * G[a, b]
    if not (tr > 0.0 and fro < math.inf):
        return False
    err = (16.0 * m + 64.0) * EPS * tr
    lam_max = math.sqrt(fro) * (1.0 + 64.0 * EPS) + err
    return _cholesky6(G, ratio * lam_max + err, L)


@njit(cache=True, error_model="numpy")
def _full_rank_by_gram(geo):
    """True when ``W_e`` (eq. 2.13, the engaged contacts of ``geo``) certainly has rank 6.

    ``G = W_e W_e^T`` (:func:`_weighted_gram` at unit weights) has the squared singular
    values of ``W_e`` as its eigenvalues, so ``lambda_min > GRAM_FULL_RANK lambda_max``
    proves ``sigma_min > 1e-4 sigma_max``, far above the SVD's ``RANK_RTOL``; the SVD
    then has nothing to decide.  First the proof of :func:`_eigenvalue_floor_proved` (a
    Cholesky factor, no LAPACK); where it does not prove it, the eigenvalues (eigvalsh,
    computed to about ``eps lambda_max``) decide, as they always did.  False means "not
    proved" (the caller runs the SVD).
    """
    return _gram_full_rank(
        _weighted_gram(geo, np.ones(geo.shape[0])), geo.shape[0], np.empty((6, 6))
    )


@njit(cache=True, error_model="numpy")
def _gram_full_rank(G, m, L):
    """:func:`_full_rank_by_gram` from ``G = W_e W_e^T`` (6, 6) over ``m`` contacts;
    ``L`` (6, 6) scratch."""
    if _eigenvalue_floor_proved(G, GRAM_FULL_RANK, m, L):
        return True
    lam = np.linalg.eigvalsh(G)
    return lam[0] > GRAM_FULL_RANK * lam[5]


#: ``M0 = H0^-1`` comes from a Cholesky factor of ``H0`` when ``lambda_min(H0) >=
#: M0_DIRECT lambda_max(H0)`` is proved (:func:`_eigenvalue_floor_proved`): no eigenvalue
#: is then anywhere near the pseudo-inverse's cutoff (1e-12 lambda_max), and the two
#: ways agree to about ``cond(H0) eps <= 1e4 eps``.  Otherwise the eigen-decomposition.
M0_DIRECT = 1e-4
#: The pseudo-inverse's relative eigenvalue cutoff (:func:`_cold_start_inverse`).
M0_CUTOFF = 1e-12


@njit(cache=True, error_model="numpy")
def _inverse_from_cholesky(L, M):
    """``M = (L L^T)^-1 = L^-T L^-1`` (6, 6), exactly symmetric, for the lower Cholesky
    factor ``L``; ``L``'s upper triangle is overwritten by ``L^-1`` transposed."""
    # X = L^-1 (lower), stored transposed in L's strict upper triangle and in d
    d = np.empty(6)
    for j in range(6):
        d[j] = 1.0 / L[j, j]
        for i in range(j + 1, 6):
            t = 0.0
            for k in range(j, i):
                t += L[i, k] * (d[j] if k == j else L[j, k])
            L[j, i] = -t / L[i, i]
    # M = X^T X: M[a, b] = sum_{k >= max(a, b)} X[k, a] X[k, b]
    for a in range(6):
        for b in range(a + 1):
            t = 0.0
            for k in range(a, 6):
                xa = d[a] if k == a else L[a, k]
                xb = d[b] if k == b else L[b, k]
                t += xa * xb
            M[a, b] = t
            M[b, a] = t


@njit(cache=True, error_model="numpy")
def _inverse_where_proved(G, ratio, m, M):
    """``M = G^-1`` (6, 6) from a Cholesky factor of ``G`` (6, 6, a Gram matrix of
    :func:`_weighted_gram` over ``m`` contacts, largest weight 1), done only where
    :func:`_eigenvalue_floor_proved` proves ``lambda_min >= ratio lambda_max``: then
    True.  False when not proved (``M`` untouched; the caller takes its LAPACK path)."""
    return _inverse_where_proved_into(G, ratio, m, M, np.empty((6, 6)))


@njit(cache=True, error_model="numpy")
def _inverse_where_proved_into(G, ratio, m, M, L):
    """:func:`_inverse_where_proved` with ``L`` (6, 6) as scratch."""
    if _eigenvalue_floor_proved(G, ratio, m, L) and _cholesky6(G, 0.0, L):
        _inverse_from_cholesky(L, M)
        return True
    return False


@njit(cache=True, error_model="numpy")
def _cold_start_inverse(H0, m, M):
    """``M = H0^+`` (6, 6), the cold start's inverse (:func:`pack_model`): ``H0^-1`` from
    a Cholesky factor where :data:`M0_DIRECT` is proved, else the pseudo-inverse from
    the eigen-decomposition with eigenvalues under ``M0_CUTOFF`` times the largest
    dropped.  ``m`` contacts (the rounding bound of :func:`_eigenvalue_floor_proved`)."""
    if not _inverse_where_proved(H0, M0_DIRECT, m, M):
        _pseudo_inverse(H0, M)


@njit(cache=True, error_model="numpy")
def _pseudo_inverse(H0, M):
    """``M = H0^+`` (6, 6) from the eigen-decomposition of ``H0`` (6, 6, symmetric), the
    eigenvalues under ``M0_CUTOFF`` times the largest dropped."""
    lam, V = np.linalg.eigh(H0)
    lmax = 0.0
    for k in range(6):
        lmax = max(lmax, abs(lam[k]))
    for a in range(6):
        for b in range(6):
            acc = 0.0
            for k in range(6):
                if abs(lam[k]) > M0_CUTOFF * lmax:
                    acc += V[a, k] * V[b, k] / lam[k]
            M[a, b] = acc


@njit(cache=True, error_model="numpy")
def grasp_tables(P, N, mu, s, bidirectional, size):
    """:func:`model_tables` of point contacts without force bounds (today's model)."""
    m = P.shape[0]
    return model_tables(
        P, N, mu, s, bidirectional, np.zeros(m), np.full(m, math.inf), np.zeros(m), size
    )


@njit(cache=True, error_model="numpy")
def model_tables(P, N, mu, s, bidirectional, lo, hi, gamma, size):
    """Geometry table, default inverse weights, the range split of W and the packed model
    of one grasp, in one compiled call (a grasp that changes every tick pays it each time).

    Parameters: ``P`` (m, 3) positions [m] and ``N`` (m, 3) unit inward normals (object
    frame), ``mu`` (m,) friction, ``s`` (m,) engagement, ``bidirectional`` (m,) bool;
    the contact model (``docs/design.md``, "The contact model"): ``lo``, ``hi`` (m,)
    normal force bounds [N] (for a bi-directional contact ``hi`` bounds ``||f||`` and
    ``lo`` is ignored), ``gamma`` (m,) torsional friction [m] (cone contacts only);
    ``size`` the grasp's size [m].  Everything is computed in the grasp's frame of
    :func:`frame_tables`: ``geo`` holds the positions ``(p_i - c) / L``, the model the
    frame.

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
    geo, kind, winv, ones, Pn, center, H0, M0, L, eye, pnull, model = tables_workspace(P.shape[0])
    rank, U = model_tables_into(
        P, N, mu, s, bidirectional, lo, hi, gamma, size,
        geo, kind, winv, ones, Pn, center, H0, M0, L, eye, pnull, model,
    )  # fmt: skip
    return geo, winv, pnull, U, rank, model


@njit(cache=True, error_model="numpy", inline="always")
def tables_workspace(m):
    """The arrays :func:`model_tables_into` writes, for grasps of ``m`` contacts:
    ``(geo (m, GEO_COLUMNS), kind (m,), winv (m,), ones (m,), positions (m, 3),
    center (3,), H0, M0, L, eye, pnull (6, 6 each), model (model_size(m),))``.  One
    workspace serves one grasp at a time; a loop over grasps reuses it (a compiled
    allocation is a malloc and a free, about 17 ns, and a grasp's tables took fifteen;
    docs/design.md, "One workspace for a loop's tables")."""
    return (
        np.empty((m, layout.GEO_COLUMNS)),
        np.empty(m),
        np.empty(m),
        np.ones(m),
        np.empty((m, 3)),
        np.empty(3),
        np.empty((6, 6)),
        np.empty((6, 6)),
        np.empty((6, 6)),
        np.empty((6, 6)),
        np.empty((6, 6)),
        np.empty(layout.O_GEO + (layout.GEO_COLUMNS + 3) * m + 6 * layout.WORK_ROWS),
    )


@njit(cache=True, error_model="numpy")
def model_tables_into(
    P, N, mu, s, bidirectional, lo, hi, gamma, size,
    geo, kind, winv, ones, Pn, center, H0, M0, L, U, pnull, model,
):  # fmt: skip
    """:func:`model_tables` into the arrays of :func:`tables_workspace` (for the grasp's
    m, passed one by one rather than as a tuple unpacked on every call):
    ``geo``, ``winv``, ``pnull`` and ``model`` are the results,
    the rest scratch (``ones`` must hold ones).  Returns ``(rank, U)``: ``U`` is the
    ``eye`` passed, set to the identity, unless the SVD ran."""
    m = P.shape[0]
    length, _ = frame_tables_into(P, s, size, Pn, center)
    n = 0
    for i in range(m):
        for k in range(3):
            geo[i, k] = Pn[i, k]
            geo[i, 3 + k] = N[i, k]
        geo[i, 6] = mu[i]
        kind[i] = (
            layout.CONTACT_OFF
            if s[i] == 0.0
            else (layout.CONTACT_FREE if bidirectional[i] else layout.CONTACT_CONE)
        )
        geo[i, 7] = kind[i]
        geo[i, 8] = s[i]
        n += kind[i] != layout.CONTACT_OFF
        free = bidirectional[i]
        geo[i, layout.G_LO] = 0.0 if free else lo[i]
        geo[i, layout.G_HI] = hi[i]
        geo[i, layout.G_GAMMA] = 0.0 if free else gamma[i] / length
        ext = hi[i] < math.inf or (not free and (lo[i] > 0.0 or gamma[i] > 0.0))
        geo[i, layout.G_EXT] = 1.0 if ext else 0.0
    inverse_weights_into(s, ones, kind, winv)
    # H0 = W D^-1 W^T (eq. 2.13) and its inverse M0 (the cold start); where every engaged
    # contact's inverse weight is 1, H0 is also the Gram matrix G = W_e W_e^T of the rank
    # test, and M0's proof (lambda_min >= M0_DIRECT lambda_max) proves rank 6 as well
    unit = True
    for i in range(m):
        unit = unit and (kind[i] == layout.CONTACT_OFF or winv[i] == 1.0)
    _weighted_gram_into(geo, winv, H0)
    direct = _inverse_where_proved_into(H0, M0_DIRECT, m, M0, L)
    rank = 0
    U[:, :] = 0.0
    for a in range(6):
        U[a, a] = 1.0
    if n > 0 and (
        (unit and direct) or _gram_full_rank(H0 if unit else _weighted_gram(geo, ones), m, L)
    ):
        rank = 6  # range(W_e) is all of R^6: any orthonormal basis will do
    elif n > 0:
        n_soft = 0
        for i in range(m):
            n_soft += kind[i] != layout.CONTACT_OFF and geo[i, layout.G_GAMMA] > 0.0
        # W_e = [I3 ...; [p_i]x ...], eq. (2.13), then the torsion columns (0, gamma'' n_i)
        We = np.zeros((6, 3 * n + n_soft))
        j = 0
        js = 3 * n
        for i in range(m):
            if kind[i] == layout.CONTACT_OFF:
                continue
            px, py, pz = Pn[i, 0], Pn[i, 1], Pn[i, 2]
            c = 3 * j
            We[0, c] = We[1, c + 1] = We[2, c + 2] = 1.0
            We[3, c + 1], We[3, c + 2] = -pz, py
            We[4, c], We[4, c + 2] = pz, -px
            We[5, c], We[5, c + 1] = -py, px
            j += 1
            if geo[i, layout.G_GAMMA] > 0.0:
                for k in range(3):
                    We[3 + k, js] = geo[i, layout.G_GAMMA] * N[i, k]
                js += 1
        # U (6, 6) is all that is needed: the thin SVD skips the 3n x 3n right factor,
        # except for one contact (3n = 3 < 6), where the full one gives U's complement
        U, sv, _ = np.linalg.svd(We, full_matrices=We.shape[1] < 6)
        if sv[0] > 0.0:
            for k in range(sv.shape[0]):
                rank += sv[k] > RANK_RTOL * sv[0]
    for a in range(6):
        for b in range(6):
            acc = 0.0
            for k in range(rank, 6):
                acc += U[a, k] * U[b, k]
            pnull[a, b] = acc
    if not direct:
        _pseudo_inverse(H0, M0)
    _pack_model_into(geo, winv, pnull, bidirectional, center, length, H0, M0, model)
    return rank, U


@njit(cache=True, error_model="numpy")
def exact_tables(P, N, mu, s, bidirectional, lo, hi, gamma, size, n_slots):
    """:func:`model_tables` and the model with its first page of ``n_slots`` result slots
    (:func:`paged`), in one compiled call: what :func:`flrs_core.exact.kernel_inputs`
    needs of a new grasp.  Arguments as :func:`model_tables` (for point contacts without
    bounds: ``lo`` 0, ``hi`` inf, ``gamma`` 0, which is :func:`grasp_tables`).

    Returns ``(geo, winv, pnull, basis, rank, model, paged, F, margins, duals,
    certificates, torques)``: the first three as :func:`model_tables`, ``basis`` (6, rank)
    the first ``rank`` columns of its ``U`` (C-contiguous: an orthonormal basis of
    range(W_e)), ``paged`` the paged model, ``model`` the view of its first
    ``model_size(m)`` entries (the model without a page: the kernel's entry refuses it),
    and the page's slots as views of it (at the offsets of :func:`_page_layout`,
    writable here).
    """
    geo, winv, pnull, U, rank, model = model_tables(P, N, mu, s, bidirectional, lo, hi, gamma, size)
    basis = np.empty((6, rank))
    for a in range(6):
        for k in range(rank):
            basis[a, k] = U[a, k]
    m = P.shape[0]
    pm = _first_page(model, m, n_slots)
    head, f, g, d, c, t, length = layout._page_layout(m, n_slots)
    return (
        geo,
        winv,
        pnull,
        basis,
        rank,
        pm[:head],
        pm,
        pm[f:g].reshape((n_slots, m, 3)),
        pm[g:d].reshape((n_slots, m)),
        pm[d:c].reshape((n_slots, 6)),
        pm[c:t].reshape((n_slots, 6)),
        pm[t:length].reshape((n_slots, m)),
    )


@njit(cache=True, error_model="numpy", inline="always")
def buffer_parts(buf, m):
    """``(P (m, 3), N (m, 3), mu (m,), s (m,))``: views of a grasp buffer (8 m,) of
    :func:`grasp_buffer` (positions, unit normals, friction, engagement)."""
    P = buf[BUF_P * m : BUF_N * m].reshape((m, 3))
    N = buf[BUF_N * m : BUF_MU * m].reshape((m, 3))
    return P, N, buf[BUF_MU * m : BUF_S * m], buf[BUF_S * m : BUF_LEN * m]


@njit(cache=True, error_model="numpy")
def nearby_grasp(buf_a, bidirectional_a, buf_b, bidirectional_b, size):
    """Is grasp b grasp a with its contacts moved a little: the same bi-directional flags
    and disengaged contacts (``s_i = 0``), every contact moved by at most
    ``WARM_KEEP_MOVE * size`` [m] and every unit normal turned by at most
    ``WARM_KEEP_ANGLE`` [rad]?  ``buf_a``, ``buf_b`` (8 m,) grasp buffers
    (:func:`grasp_buffer`) of the same m, ``bidirectional_*`` (m,) bool, object frame."""
    m = bidirectional_a.shape[0]
    Pa, Na, _, sa = buffer_parts(buf_a, m)
    Pb, Nb, _, sb = buffer_parts(buf_b, m)
    reach = WARM_KEEP_MOVE * size
    cos_turn = math.cos(WARM_KEEP_ANGLE)
    for i in range(m):
        if bidirectional_a[i] != bidirectional_b[i] or (sa[i] == 0.0) != (sb[i] == 0.0):
            return False
        dx, dy, dz = Pa[i, 0] - Pb[i, 0], Pa[i, 1] - Pb[i, 1], Pa[i, 2] - Pb[i, 2]
        if math.sqrt(dx * dx + dy * dy + dz * dz) > reach:
            return False
        if Na[i, 0] * Nb[i, 0] + Na[i, 1] * Nb[i, 1] + Na[i, 2] * Nb[i, 2] < cos_turn:
            return False
    return True


@njit(cache=True, error_model="numpy")
def exact_setup(buf, bidirectional, lo, hi, gamma, size, n_slots):
    """The exact solver's inputs of one grasp: ``(paged model, rank)``.

    ``buf`` (8 m,) a grasp buffer (:func:`grasp_buffer`), ``bidirectional`` (m,) bool,
    the contact model ``lo``, ``hi``, ``gamma`` (m,) and ``size`` [m] as
    :func:`model_tables` takes them (point contacts without
    bounds: 0, inf, 0), with the tolerances and wrench limit of
    :mod:`flrs_core.constants`.  Returns the packed model followed by a fresh page of
    ``n_slots`` result slots (:func:`flrs_core._result_pages.paged`) and the rank of the
    engaged contacts' grasp matrix.  The geometry table, inverse weights and null-space
    projector are the model's own entries; the range basis is not kept (only Clarabel
    asks for it, from :func:`exact_tables`).
    """
    m = bidirectional.shape[0]
    P, N, mu, s = buffer_parts(buf, m)
    _, _, _, _, rank, model = model_tables(P, N, mu, s, bidirectional, lo, hi, gamma, size)
    return _first_page(model, m, n_slots), rank


@njit(cache=True, error_model="numpy", inline="always")
def _first_page(model, m, n_slots):
    """The packed ``model`` of ``m`` contacts followed by a fresh page of ``n_slots``
    result slots (:func:`flrs_core._model_layout._page_layout`): page index 0, the slot
    count, zero torques; the other slots are written by every solve."""
    head, _, _, _, _, t, length = layout._page_layout(m, n_slots)
    pm = np.empty(length)
    pm[:head] = model[:head]
    pm[head] = 0.0
    pm[head + 1] = n_slots
    pm[t:] = 0.0
    return pm


@njit(cache=True, error_model="numpy")
def _pack_model(geo, winv, pnull, bidirectional, center, length, H0, M0):
    """:func:`pack_model` with ``H0 = sum_i (1/w_i) W_i W_i^T`` over the engaged contacts
    (eq. 2.13, :func:`_weighted_gram`) and ``M0`` = :func:`_cold_start_inverse` of it,
    both (6, 6), computed by the caller."""
    m = geo.shape[0]
    # model_size(m) doubles
    out = np.empty(layout.O_GEO + (layout.GEO_COLUMNS + 3) * m + 6 * layout.WORK_ROWS)
    _pack_model_into(geo, winv, pnull, bidirectional, center, length, H0, M0, out)
    return out


@njit(cache=True, error_model="numpy")
def _pack_model_into(geo, winv, pnull, bidirectional, center, length, H0, M0, out):
    """:func:`_pack_model` written into ``out`` (``model_size(m)`` doubles)."""
    m = geo.shape[0]
    out[:] = 0.0
    # b0 = sum_i s_i W_i n_i over cone contacts = (sum s n, sum s p x n), summed in place
    b0 = out[layout.O_B0 : layout.O_B0 + 6]
    ncone = 0
    n_ext = 0
    lomax = 0.0
    lo2 = 0.0
    for i in range(m):
        if geo[i, 7] != layout.CONTACT_OFF and geo[i, layout.G_EXT] != 0.0:
            n_ext += 1
        if geo[i, 7] != layout.CONTACT_CONE:
            continue
        ncone += 1
        if geo[i, layout.G_EXT] != 0.0:
            lomax = max(lomax, geo[i, layout.G_LO])
            lo2 += geo[i, layout.G_LO] * geo[i, layout.G_LO]
        c = geo[i, 8]
        px, py, pz = geo[i, 0], geo[i, 1], geo[i, 2]
        nx, ny, nz = geo[i, 3], geo[i, 4], geo[i, 5]
        b0[0] += c * nx
        b0[1] += c * ny
        b0[2] += c * nz
        b0[3] += c * (py * nz - pz * ny)
        b0[4] += c * (pz * nx - px * nz)
        b0[5] += c * (px * ny - py * nx)
    for a in range(6):
        for b in range(6):
            out[layout.O_M0 + 6 * a + b] = M0[a, b]
            out[layout.O_PNULL + 6 * a + b] = pnull[a, b]
    rankdef = False
    for a in range(6):
        for b in range(6):
            rankdef = rankdef or pnull[a, b] != 0.0
    out[layout.O_M] = m
    out[layout.O_RANKDEF] = 1.0 if rankdef else 0.0
    out[layout.O_CERT_TOL] = CERTIFICATE_TOL
    out[layout.O_WRENCH_RTOL] = WRENCH_RTOL
    out[layout.O_CONE_ATOL] = CONE_ATOL
    out[layout.O_HS] = max(np.trace(H0) / 6.0, 1e-300)
    out[layout.O_NCONE] = ncone
    out[layout.O_QLIMIT] = MAGNITUDE_LIMIT
    out[layout.O_CX] = center[0]
    out[layout.O_CY] = center[1]
    out[layout.O_CZ] = center[2]
    out[layout.O_L] = length
    out[layout.O_LINV] = 1.0 / length
    out[layout.O_EXT] = n_ext
    out[layout.O_LOMAX] = lomax
    out[layout.O_LONORM] = math.sqrt(lo2)
    for i in range(m):
        for k in range(layout.GEO_COLUMNS):
            out[layout.O_GEO + layout.GEO_COLUMNS * i + k] = geo[i, k]
        out[layout.O_GEO + layout.GEO_COLUMNS * m + i] = winv[i]
        out[layout.O_GEO + (layout.GEO_COLUMNS + 1) * m + i] = 1.0 / (1.0 + geo[i, 6] ** 2)
        out[layout.O_GEO + (layout.GEO_COLUMNS + 2) * m + i] = 1.0 if bidirectional[i] else 0.0


@njit(cache=True, error_model="numpy")
def _reweighted_model(model, geo, winv, pnull, bidirectional):
    """The packed model of ``model``'s grasp with the inverse weights ``winv`` (m,)
    instead of its own: :func:`_pack_model` of ``geo``, ``pnull`` and ``bidirectional``
    (m,) with the frame that ``model``'s header holds."""
    H0 = _weighted_gram(geo, winv)
    M0 = np.empty((6, 6))
    _cold_start_inverse(H0, geo.shape[0], M0)
    return _pack_model(
        geo,
        winv,
        pnull,
        bidirectional,
        model[layout.O_CX : layout.O_CX + 3],
        model[layout.O_L],
        H0,
        M0,
    )


def pack_model(geo, winv, pnull, bidirectional=None, center=(0.0, 0.0, 0.0), length=1.0):
    """Pack the per-grasp kernel inputs into one flat float64 array (compiled).

    Parameters
    ----------
    geo : (m, GEO_COLUMNS) per contact ``p`` (the grasp's frame, see ``center``), unit
        inward ``n``, ``mu``, kind (``CONTACT_*``), engagement ``s`` and the contact
        model's columns (as :func:`model_tables` builds it; a table of the first 9
        columns only gets point contacts without bounds).
    winv : (m,) inverse norm weights ``1/w_i`` (> 0 for engaged contacts).
    pnull : (6, 6) projector ``N N^T`` onto the wrenches no force can produce.
    bidirectional : (m,) bool, optional; such contacts report margin ``inf`` even when
        disengaged (kind ``CONTACT_OFF``).  Default: the ``CONTACT_FREE`` ones.
    center, length : the grasp's frame (:mod:`flrs_core.frame`) in which ``geo``'s
        positions are given: c (3,) [m] and L [m], a power of two.  Wrenches, warm starts,
        duals and certificates cross the kernel's boundary in the object frame.

    The cold-start data ``M0 = (W D^-1 W^T)^+`` (engaged contacts, every cone treated
    as inactive), ``b0 = sum_i s_i W_i n_i`` (cone contacts) and the Hessian scale
    ``hs = trace(W D^-1 W^T) / 6`` are computed here; the header's tolerances and wrench
    limit are those of :mod:`flrs_core.constants`.  The array ends with the kernel's
    scratch rows (:func:`work`): the kernel holds the GIL, so one model serves every
    thread, and the scratch costs no extra argument per call.
    """
    geo = np.ascontiguousarray(geo, dtype=np.float64)
    if geo.shape[1] < layout.GEO_COLUMNS:  # the first 9 columns: point contacts, no bounds
        full = np.zeros((geo.shape[0], layout.GEO_COLUMNS))
        full[:, : geo.shape[1]] = geo
        full[:, layout.G_HI] = math.inf
        geo = full
    if bidirectional is None:
        bidirectional = geo[:, 7] == layout.CONTACT_FREE
    winv = np.ascontiguousarray(winv, dtype=np.float64)
    H0 = _weighted_gram(geo, winv)
    M0 = np.empty((6, 6))
    _cold_start_inverse(H0, geo.shape[0], M0)
    pnull = np.ascontiguousarray(pnull, dtype=np.float64)
    bidirectional = np.ascontiguousarray(bidirectional, dtype=np.bool_)
    center = np.ascontiguousarray(center, dtype=np.float64)
    return _pack_model(geo, winv, pnull, bidirectional, center, float(length), H0, M0)

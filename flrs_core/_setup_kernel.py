"""A new grasp's compiled set-up, one call and one array back each (issue #15).

:func:`grasp_buffer` checks and copies the numbers a :class:`flrs_core.Grasp` holds into
one array, of which the Grasp takes views only when asked; :func:`exact_setup` builds
the exact solver's paged model (:func:`flrs_core._dual_kernel.model_tables`, then the
first page of result slots) from that array.  A grasp whose contacts move every tick
pays both once per tick, so each returns one array: numba boxes every returned array
(about a microsecond each), and the solvers take their views in Python
(``docs/design.md``, "A new grasp in two compiled calls").
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (its cache locator, before the first @njit)
from ._dual_kernel import _page_layout, accept_grasp, model_tables
from .constants import CERTIFICATE_TOL, CONE_ATOL, MAGNITUDE_LIMIT, WRENCH_RTOL

#: Where a grasp buffer (8 m,) keeps its parts: positions [0, 3m), unit normals
#: [3m, 6m), friction [6m, 7m), engagement [7m, 8m) (multiples of m).
BUF_P, BUF_N, BUF_MU, BUF_S, BUF_LEN = 0, 3, 6, 7, 8


@njit(cache=True, error_model="numpy")
def grasp_buffer(P, N, mu, mu_all, s, limit, coincident_tol):
    """:func:`flrs_core._dual_kernel.accept_grasp` and a grasp's numbers in one array:
    ``(ok, buf, scale)``.

    ``P`` (m, 3) positions [m], ``N`` (m, 3) normals (any length), object frame, float64
    C-contiguous; ``mu`` (m,) friction, or empty for ``mu_all`` at every contact; ``s``
    (m,) engagement, or empty for all 1.  ``buf`` (8 m,) holds copies of ``P``, the unit
    normals, ``mu`` and ``s`` at the offsets ``BUF_*`` times m; ``scale`` [m] the
    grasp's size.  ``ok`` as :func:`accept_grasp`: when False, the caller runs the full
    checks, which name the problem.
    """
    m = P.shape[0]
    buf = np.empty(BUF_LEN * m)
    if not ((mu.shape[0] == 0 or mu.shape[0] == m) and (s.shape[0] == 0 or s.shape[0] == m)):
        return False, buf, 0.0
    for i in range(m):
        for k in range(3):
            buf[3 * i + k] = P[i, k]
        buf[BUF_MU * m + i] = mu_all if mu.shape[0] == 0 else mu[i]
        buf[BUF_S * m + i] = 1.0 if s.shape[0] == 0 else s[i]
    Pc = buf[: 3 * m].reshape((m, 3))
    ok, U, scale = accept_grasp(
        Pc, N, buf[BUF_MU * m : BUF_S * m], buf[BUF_S * m :], limit, coincident_tol
    )
    if ok:
        for i in range(m):
            for k in range(3):
                buf[BUF_N * m + 3 * i + k] = U[i, k]
    return ok, buf, scale


@njit(cache=True, error_model="numpy")
def exact_setup(buf, bidirectional, lo, hi, gamma, size, n_slots):
    """The exact solver's inputs of one grasp: ``(paged model, rank)``.

    ``buf`` (8 m,) a grasp buffer (:func:`grasp_buffer`), ``bidirectional`` (m,) bool,
    the contact model ``lo``, ``hi``, ``gamma`` (m,) and ``size`` [m] as
    :func:`flrs_core._dual_kernel.model_tables` takes them (point contacts without
    bounds: 0, inf, 0), with the tolerances and wrench limit of
    :mod:`flrs_core.constants`.  Returns the packed model followed by a fresh page of
    ``n_slots`` result slots (:func:`flrs_core._dual_kernel.paged`) and the rank of the
    engaged contacts' grasp matrix.  The geometry table, inverse weights and null-space
    projector are the model's own entries; the range basis is not kept (only Clarabel
    asks for it, from :func:`flrs_core._dual_kernel.exact_tables`).
    """
    m = bidirectional.shape[0]
    P = buf[: 3 * m].reshape((m, 3))
    N = buf[BUF_N * m : BUF_MU * m].reshape((m, 3))
    mu = buf[BUF_MU * m : BUF_S * m]
    s = buf[BUF_S * m :]
    _, _, _, _, rank, model = model_tables(
        P,
        N,
        mu,
        s,
        bidirectional,
        lo,
        hi,
        gamma,
        CERTIFICATE_TOL,
        WRENCH_RTOL,
        CONE_ATOL,
        MAGNITUDE_LIMIT,
        size,
    )
    head, _, _, _, _, t, length = _page_layout(m, n_slots)
    pm = np.empty(length)
    pm[:head] = model[:head]
    pm[head] = 0.0
    pm[head + 1] = n_slots
    pm[t:] = 0.0
    return pm, rank

"""Compiled loops of :func:`flrs_core.many.solve_many`: many grasps, one call.

Each loop takes a block of grasps ``[lo, hi)`` and, for every grasp, does in compiled
code what ``solve(Grasp(P[i], N[i], mu[i], ...), Q[i, j], method=...)`` does in Python:
the acceptance pass of :class:`flrs_core.Grasp` (:func:`_grasp_kernel.accept_grasp_into`),
the solver's per-grasp tables, and the solves.  The helpers are the very functions the
single-grasp path calls, so that a row here is the single solve, bit for bit.  The loops
release the GIL (``nogil``): :mod:`flrs_core.many` hands blocks to worker threads.

Rows the loops cannot finish alone (a grasp the acceptance pass does not accept, a
kernel exit that the single path hands to Python: an unverified certificate, no
convergence, a numerical failure) are flagged ``CODE_PYTHON`` and re-solved by the
public Python path, so the results stay identical.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (its cache locator, before the first @njit)
from ._dual_kernel import _solve_one, certificate_verdict
from ._flrs_kernel import (
    BAD_WRENCH,
    INFO_SIZE,
    WRENCH_NOT_IN_RANGE,
    _flrs_core,
    flrs_scratch,
    flrs_tables,
)
from ._grasp_kernel import (
    _reweighted_model,
    accept_grasp_into,
    inverse_weights,
    model_tables_into,
    tables_workspace,
)
from ._model_layout import CODE_INFEASIBLE, R_CERT, _work
from ._result_pages import _start

__all__ = [
    "CODE_PYTHON",
    "FLRS_INFO_COLUMNS",
    "INFO_COLUMNS",
    "flrs_rows",
    "optimal_rows",
]

#: Row code: the compiled loop did not answer this row; the Python path must.
CODE_PYTHON = -1
#: ``info`` columns per row: kernel code, iterations, residual.
INFO_COLUMNS = 3


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _accept_or_flag(P, N, mu, s, i, info, U, big):
    """:func:`_grasp_kernel.accept_grasp_into` of grasp ``i`` (unit normals into ``U``
    (m, 3), ``big`` (m,) scratch): ``(ok, size [m])``; a grasp it refuses gets
    ``info[i, :, 0] = CODE_PYTHON``."""
    ok, scale = accept_grasp_into(P[i], N[i], mu[i], s[i], U, big)
    if not ok:
        for j in range(info.shape[1]):
            info[i, j, 0] = CODE_PYTHON
    return ok, scale


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _grasp_row(a, i):
    """Grasp ``i``'s row (m,) of a per-contact input given as (k, m) or as one row (1, m)
    for every grasp."""
    return a[i if a.shape[0] > 1 else 0]


@njit(cache=True, nogil=True, error_model="numpy")
def optimal_rows(
    lo,
    hi,
    P,
    N,
    mu,
    s,
    bidir,
    weights,
    weighted,
    fmin,
    fmax,
    tors,
    Q,
    shift,
    max_iter,
    tol,
    F,
    margins,
    info,
    torques,
):
    """The exact solver (:func:`flrs_core.exact.solve_optimal`, cold start) for grasps
    ``lo..hi-1``, each against its ``n`` wrenches.

    Inputs (C-contiguous float64 unless said): ``P`` (k, m, 3) positions [m], ``N``
    (k, m, 3) normals (any length), ``mu`` (k, m), ``s`` (k, m) engagement, ``bidir``
    (k, m) bool, ``weights`` (k, m) norm weights (read when ``weighted``), the contact
    model ``fmin``, ``fmax`` [N] (normal force bounds) and ``tors`` [m] (torsional
    friction), each (k, m) or (1, m) (one row for every grasp;
    :func:`_grasp_kernel.model_tables`), ``Q`` (k, n, 6) wrenches [N, N m], all in the
    object frame; ``shift`` the cone shift [N]; ``max_iter``, ``tol`` the Newton budget
    and target.  :class:`flrs_core.Grasp`'s checks take their limits from
    :mod:`flrs_core.constants`.

    Outputs per row (i, j): ``F`` (k, n, m, 3) [N], ``margins`` (k, n, m) [N], ``info``
    (k, n, ``INFO_COLUMNS``), ``torques`` (k, n, m) [N m] (zeros in: only soft contacts
    write theirs).  Rows left to Python get ``info[i, j, 0] = CODE_PYTHON``: every row of
    a grasp that the acceptance pass refuses, and an infeasible row whose certificate
    fails the single path's second test (:func:`_dual_kernel.certificate_verdict`, on
    the default, unweighted model).
    """
    n, m = Q.shape[1], P.shape[1]
    empty = np.empty(0)
    dual = np.empty(6)
    # one workspace for the block's grasps (the single path allocates its tables)
    U, big = np.empty((m, 3)), np.empty(m)
    geo, kind, winv, ones, Pn, center, H0, M0, L, eye, pnull, model = tables_workspace(m)
    for i in range(lo, hi):
        ok, scale = _accept_or_flag(P, N, mu, s, i, info, U, big)
        if not ok:
            continue
        # (the single path's grasp_tables is model_tables at lo 0, hi inf, gamma 0)
        f_lo, f_hi, tau = _grasp_row(fmin, i), _grasp_row(fmax, i), _grasp_row(tors, i)
        model_tables_into(
            P[i], U, mu[i], s[i], bidir[i], f_lo, f_hi, tau, scale,
            geo, kind, winv, ones, Pn, center, H0, M0, L, eye, pnull, model,
        )  # fmt: skip
        solver = model
        if weighted:
            solver = _reweighted_model(
                model, geo, inverse_weights(s[i], weights[i], geo[:, 7]), pnull, bidir[i]
            )
        S = _work(solver)
        for j in range(n):
            _start(solver, S, Q[i, j], empty)
            code, it, res = _solve_one(
                solver,
                shift,
                False,
                max_iter,
                tol,
                F[i, j],
                torques[i, j],
                margins[i, j],
                dual,
                S,
                True,
            )
            if code == CODE_INFEASIBLE:
                # the single path re-verifies with the default (unweighted) model
                valid = certificate_verdict(model, shift, Q[i, j].copy(), S[R_CERT, :6].copy())[0]
                if not valid:
                    code = CODE_PYTHON
            info[i, j, 0] = code
            info[i, j, 1] = it
            info[i, j, 2] = res


# --------------------------------------------------------------------------------------
# FLRS (solve_many(method="flrs"))
# --------------------------------------------------------------------------------------
#: ``info`` columns per FLRS row: the FLRS kernel's ``info``
#: (:data:`flrs_core._flrs_kernel.INFO_SIZE`: code, iterations, residual, C_max,
#: certified, fraction outside the range), the code ``CODE_PYTHON`` for rows left to
#: Python.
FLRS_INFO_COLUMNS = INFO_SIZE


@njit(cache=True, nogil=True, error_model="numpy")
def flrs_rows(lo, hi, P, N, mu, s, bidir, fmin, fmax, Q, fpar, ipar, F, margins, info):
    """FLRS (:func:`flrs_core.solve`, ``method="flrs"``) for grasps ``lo..hi-1``, each
    against its ``n`` wrenches, as ``solve(Grasp(P[i], N[i], mu[i], ...), Q[i, j],
    method="flrs", ...)`` runs it: the acceptance pass of :class:`flrs_core.Grasp`
    (:func:`_grasp_kernel.accept_grasp`, whose unit normals and size the grasp holds),
    the grasp's FLRS tables (:func:`_flrs_kernel.flrs_tables`, with the default bounds
    0 and inf when the grasp has none, as :func:`flrs_core._flrs_driver._bounds` passes
    them) and the FLRS iteration (:func:`_flrs_kernel._flrs_core`, seed chapters IV-VI)
    per wrench, with scratch shared as :func:`_flrs_kernel.flrs_batch` shares it.

    Inputs (C-contiguous float64 unless said): ``P`` (k, m, 3) positions [m], ``N``
    (k, m, 3) normals (any length), ``mu``, ``s`` (k, m) friction and engagement,
    ``bidir`` (k, m) bool, ``fmin``, ``fmax`` (k, m) or (1, m) normal force bounds [N],
    ``Q`` (k, n, 6) wrenches [N, N m], object frame; ``fpar``, ``ipar`` the packed options
    (:func:`flrs_core._flrs_driver.params`, no history).

    Outputs per row (i, j): ``F`` (k, n, m, 3) [N], ``margins`` (k, n, m) [N], ``info``
    (k, n, ``FLRS_INFO_COLUMNS``).  Rows the caller must finish in Python get
    ``info[i, j, 0] = CODE_PYTHON``: every row of a grasp the acceptance pass refuses,
    and a wrench outside the engaged contacts' range (the single path asks the exact
    solver for its verdict) or one the kernel refuses.
    """
    n = Q.shape[1]
    m = P.shape[1]
    zeros = np.zeros(m)
    infs = np.full(m, np.inf)
    hF = np.zeros((1, m, 3))
    hE = np.zeros((1, m, 3))
    hW = np.zeros((1, m, m))
    hS = np.zeros((1, 4))
    err, dF, erd, w, strength, Qn = flrs_scratch(m)
    U, big = np.empty((m, 3)), np.empty(m)
    for i in range(lo, hi):
        ok, scale = _accept_or_flag(P, N, mu, s, i, info, U, big)
        if not ok:
            continue
        a = _grasp_row(fmin, i)
        b = _grasp_row(fmax, i)
        bounded = False
        for c in range(m):
            bounded = bounded or a[c] != 0.0 or b[c] != np.inf
        if not bounded:
            a, b = zeros, infs
        geo, rng = flrs_tables(P[i], U, mu[i], s[i], bidir[i], a, b, scale)
        for j in range(n):
            _flrs_core(
                Q[i, j],
                geo,
                rng,
                fpar,
                ipar,
                F[i, j],
                err,
                dF,
                erd,
                w,
                strength,
                margins[i, j],
                info[i, j],
                hF,
                hE,
                hW,
                hS,
                Qn,
            )
            code = info[i, j, 0]
            if code == WRENCH_NOT_IN_RANGE or code == BAD_WRENCH:
                info[i, j, 0] = CODE_PYTHON

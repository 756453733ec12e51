"""Compiled loops of :func:`flrs_core.many.solve_many`: many grasps, one call.

Each loop takes a block of grasps ``[lo, hi)`` and, for every grasp, does in compiled
code what ``solve(Grasp(P[i], N[i], mu[i], ...), Q[i, j], method=...)`` does in Python:
the acceptance pass of :class:`flrs_core.Grasp` (:func:`_dual_kernel.accept_grasp`),
the solver's per-grasp tables, and the solves.  The helpers are the very functions the
single-grasp path calls, so that a row here is the single solve, bit for bit.  The loops
release the GIL (``nogil``): :mod:`flrs_core.many` runs one block per worker thread.

Rows the loops cannot finish alone (a grasp the acceptance pass does not accept, a
kernel exit that the single path hands to Python: an unverified certificate, no
convergence, a numerical failure) are flagged ``CODE_PYTHON`` and re-solved by the
public Python path, so the results stay identical.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (its cache locator, before the first @njit)
from ._dual_kernel import (
    CODE_INFEASIBLE,
    O_CX,
    O_L,
    O_NCONE,
    R_CERT,
    _pack_model,
    _solve_one,
    _start,
    _work,
    accept_grasp,
    certificate_quality,
    grasp_tables,
    inverse_weights,
    to_frame,
)

__all__ = ["CODE_PYTHON", "FRAME_COLUMNS", "INFO_COLUMNS", "optimal_rows"]

#: Row code: the compiled loop did not answer this row; the Python path must.
CODE_PYTHON = -1
#: ``info`` columns per row: kernel code, iterations, residual, certificate gamma and
#: violation (:func:`_dual_kernel.certificate_quality`) and the wrench in the grasp's
#: frame (6, :func:`_dual_kernel.to_frame`), the last two for infeasible rows only.
INFO_COLUMNS = 11
#: ``frames`` columns per grasp: the grasp frame's centre (3) [m], length L [m] and
#: the number of cone contacts (for the certificate's force scale).
FRAME_COLUMNS = 5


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
    Q,
    shift,
    max_iter,
    tol,
    limit,
    coincident_tol,
    cert_tol,
    wrench_rtol,
    cone_atol,
    F,
    margins,
    duals,
    certs,
    info,
    frames,
):
    """The exact solver (:func:`flrs_core.exact.solve_optimal`, cold start) for grasps
    ``lo..hi-1``, each against its ``n`` wrenches.

    Inputs (C-contiguous float64 unless said): ``P`` (k, m, 3) positions [m], ``N``
    (k, m, 3) normals (any length), ``mu`` (k, m), ``s`` (k, m) engagement, ``bidir``
    (k, m) bool, ``weights`` (k, m) norm weights (read when ``weighted``), ``Q``
    (k, n, 6) wrenches [N, N m], all in the object frame; ``shift`` the cone shift [N];
    ``max_iter``, ``tol`` the Newton budget and target; ``limit``, ``coincident_tol``
    :class:`flrs_core.Grasp`'s checks; ``cert_tol``, ``wrench_rtol``, ``cone_atol`` the
    exact solver's acceptance tolerances.

    Outputs per row (i, j): ``F`` (k, n, m, 3) [N], ``margins`` (k, n, m) [N], ``duals``
    (k, n, 6), ``certs`` (k, n, 6) (the kernel's unit certificate), ``info`` (k, n,
    ``INFO_COLUMNS``); per grasp ``frames`` (k, ``FRAME_COLUMNS``).  A grasp that the
    acceptance pass refuses gets ``info[i, :, 0] = CODE_PYTHON`` and nothing else.
    """
    n = Q.shape[1]
    empty = np.empty(0)
    for i in range(lo, hi):
        ok, U, scale = accept_grasp(P[i], N[i], mu[i], s[i], limit, coincident_tol)
        if not ok:
            for j in range(n):
                info[i, j, 0] = CODE_PYTHON
            continue
        geo, winv, pnull, _, _, model = grasp_tables(
            P[i], U, mu[i], s[i], bidir[i], cert_tol, wrench_rtol, cone_atol, limit, scale
        )
        for a in range(4):
            frames[i, a] = model[O_CX + a] if a < 3 else model[O_L]
        frames[i, 4] = model[O_NCONE]
        solver = model
        if weighted:
            winv = inverse_weights(s[i], weights[i], geo[:, 7])
            solver = _pack_model(
                geo,
                winv,
                pnull,
                cert_tol,
                wrench_rtol,
                cone_atol,
                bidir[i],
                limit,
                model[O_CX : O_CX + 3],
                model[O_L],
            )
        S = _work(solver)
        T = np.zeros(P.shape[1])  # torques: point contacts only here (stay 0)
        for j in range(n):
            _start(solver, S, Q[i, j], empty)
            code, it, res = _solve_one(
                solver, shift, False, max_iter, tol, F[i, j], T, margins[i, j], duals[i, j], S, True
            )
            for a in range(6):
                certs[i, j, a] = S[R_CERT, a]
            info[i, j, 0] = code
            info[i, j, 1] = it
            info[i, j, 2] = res
            if code == CODE_INFEASIBLE:
                # the single path re-verifies with the default (unweighted) model
                gamma, viol = certificate_quality(model, shift, Q[i, j].copy(), certs[i, j].copy())
                info[i, j, 3] = gamma
                info[i, j, 4] = viol
                qn = to_frame(model[O_CX : O_CX + 3], model[O_L], Q[i, j].copy())[0]
                for a in range(6):
                    info[i, j, 5 + a] = qn[a]

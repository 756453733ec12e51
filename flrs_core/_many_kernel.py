"""Compiled loops of :func:`flrs_core.many.solve_many`: many grasps, one call.

Each loop takes a block of grasps ``[lo, hi)`` and, for every grasp, does in compiled
code what ``solve(Grasp(P[i], N[i], mu[i], ...), Q[i, j], method=...)`` does in Python:
the acceptance pass of :class:`flrs_core.Grasp` (:func:`_grasp_kernel.accept_grasp`),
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
from ._dual_kernel import _solve_one, certificate_quality
from ._frame_kernel import to_frame
from ._grasp_kernel import _pack_model, accept_grasp, inverse_weights, model_tables
from ._model_layout import CODE_INFEASIBLE, O_CX, O_L, O_LONORM, O_NCONE, R_CERT, _work
from ._result_pages import _start

__all__ = ["CODE_PYTHON", "FRAME_COLUMNS", "INFO_COLUMNS", "optimal_rows"]

#: Row code: the compiled loop did not answer this row; the Python path must.
CODE_PYTHON = -1
#: ``info`` columns per row: kernel code, iterations, residual, certificate gamma and
#: violation (:func:`_dual_kernel.certificate_quality`) and the wrench in the grasp's
#: frame (6, :func:`_frame_kernel.to_frame`), the last two for infeasible rows only.
INFO_COLUMNS = 11
#: ``frames`` columns per grasp: the grasp frame's centre (3) [m], length L [m], the
#: number of cone contacts and ``||lo||`` [N] (the minimum normal forces; both for the
#: certificate's force scale, :func:`flrs_core.exact._force_scale`).
FRAME_COLUMNS = 6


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
    torques,
):
    """The exact solver (:func:`flrs_core.exact.solve_optimal`, cold start) for grasps
    ``lo..hi-1``, each against its ``n`` wrenches.

    Inputs (C-contiguous float64 unless said): ``P`` (k, m, 3) positions [m], ``N``
    (k, m, 3) normals (any length), ``mu`` (k, m), ``s`` (k, m) engagement, ``bidir``
    (k, m) bool, ``weights`` (k, m) norm weights (read when ``weighted``), the contact
    model ``fmin``, ``fmax`` [N] (normal force bounds) and ``tors`` [m] (torsional
    friction),
    each (k, m) or (1, m) (one row for every grasp; :func:`_grasp_kernel.model_tables`),
    ``Q``
    (k, n, 6) wrenches [N, N m], all in the object frame; ``shift`` the cone shift [N];
    ``max_iter``, ``tol`` the Newton budget and target; ``limit``, ``coincident_tol``
    :class:`flrs_core.Grasp`'s checks; ``cert_tol``, ``wrench_rtol``, ``cone_atol`` the
    exact solver's acceptance tolerances.

    Outputs per row (i, j): ``F`` (k, n, m, 3) [N], ``margins`` (k, n, m) [N], ``duals``
    (k, n, 6), ``certs`` (k, n, 6) (the kernel's unit certificate), ``info`` (k, n,
    ``INFO_COLUMNS``), ``torques`` (k, n, m) [N m] (zeros in: only soft contacts write
    theirs); per grasp ``frames`` (k, ``FRAME_COLUMNS``).  A grasp that the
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
        # (the single path's grasp_tables is model_tables at lo 0, hi inf, gamma 0)
        geo, winv, pnull, _, _, model = model_tables(
            P[i],
            U,
            mu[i],
            s[i],
            bidir[i],
            fmin[i if fmin.shape[0] > 1 else 0],
            fmax[i if fmax.shape[0] > 1 else 0],
            tors[i if tors.shape[0] > 1 else 0],
            cert_tol,
            wrench_rtol,
            cone_atol,
            limit,
            scale,
        )
        for a in range(4):
            frames[i, a] = model[O_CX + a] if a < 3 else model[O_L]
        frames[i, 4] = model[O_NCONE]
        frames[i, 5] = model[O_LONORM]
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
                duals[i, j],
                S,
                True,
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

"""The layout of the exact solver's packed per-grasp model, its scratch rows and its
result pages, and the codes its kernels read and return.

Calls between compiled functions pay for every array argument (reference counting),
and so does the call from Python (numba's dispatcher: about 50 ns per array), so the
dual kernel (:mod:`flrs_core._dual_kernel`) works on few arrays: the flat per-grasp
``model`` (:func:`flrs_core._grasp_kernel.pack_model`, read through the ``O_*``
offsets), which ends with the scratch matrix ``S`` (``WORK_ROWS`` x 6, :func:`work`)
whose rows ``R_*`` hold the vectors and 6 x 6 matrices of the iteration.  The
single-wrench entry's model also carries a page of result slots
(:func:`flrs_core._result_pages.paged`, :func:`_page_layout`): each solve writes its
forces, margins and dual into a slot of its own, which the caller hands out as
read-only views, so a solve allocates nothing and passes no output arrays.
"""

from __future__ import annotations

from numba import njit

from . import _numba_cache  # noqa: F401  (its cache locator, before the first @njit)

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
    "model_size",
    "work",
    "NO_SLOT",
    "BAD_PAGE",
    "PAGE_HEADER",
    "SLOT_EXTRA",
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


def model_size(m):
    """Length of the packed model of ``m`` contacts (:func:`pack_model`)."""
    return O_GEO + (GEO_COLUMNS + 3) * m + 6 * WORK_ROWS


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

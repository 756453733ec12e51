"""Exact contact forces: Nakamura's minimum-norm optimum (seed eqs. 2.30-2.32).

Two solvers of the same problem::

    minimize    1/2 sum_i w_i ||f_i||^2                           (eq. 2.30, weighted)
    subject to  W F = Q                                          (eq. 2.31)
                f_i - c_i n_i in K_i = {f : ||f_t|| <= mu_i f_n}  (eq. 2.32, shifted apex)

* :func:`solve_optimal` -- semismooth Newton on the 6-dimensional Lagrange dual
  (:mod:`flrs_core._dual_kernel`), a few microseconds per solve, warm-startable; it
  falls back to :func:`solve_clarabel` only when the kernel fails.
* :func:`solve_clarabel` -- the reference: the same problem as a second-order cone
  program handed to Clarabel (interior point), then polished and certified.

Conventions and choices
-----------------------
* Forces [N] and positions [m] in the object frame, wrench ``Q = (force [N], moment
  [N m])`` at the object origin.
* ``cone_shift = c`` [N] moves each cone apex inward along the normal: ``f_i - c s_i n_i``
  must lie in the friction cone (the seed's "practical Nakamura" uses the convergence
  offset ``dX = 0.05``).  Forces stay inside the true friction cone with a margin.
* Engagement ``s_i`` (appendix A.1) acts as a weight: the norm weight of contact i is
  ``w_i = weights_i / s_i^2`` (only ratios matter; they are normalized so that tiny
  engagements do not underflow) and its apex shift ``c s_i`` (the seed's ``s_i dX``).
  As ``s_i -> 0`` the contact's force goes smoothly to zero; ``s_i = 0`` removes the
  contact (``f_i = 0``).  W F = Q holds with the physical forces at every ``s``.
* Nearly disengaged contacts (``s_i / max s`` from ~1e-3 down to 1e-12, weight ratios up
  to 1e24).  A contact that must still carry load (the others cannot produce Q alone)
  keeps an O(1) force, and the optimal dual grows like ``1 / s_i^2``: the cheap
  contacts then sit at the edge of their polar cones, so the dual Hessian is
  ill-conditioned through the cone geometry itself (rescaling the dual, e.g. by the
  change of variables ``g_i = f_i / s_i``, leaves it unchanged: it is the same dual).
  The kernel solves many such instances; where it cannot, an infeasibility proof is
  first sought with uniform weights (feasibility does not depend on the weights, nor,
  without cone shift, on s; the certificate is re-verified with the true shifts), and
  otherwise :func:`solve_clarabel` answers, with its objective scaled to entries <= 1
  (the interior point, a primal-dual method, stays well scaled).  Tested: CONVERGED
  (certified) or INFEASIBLE (verified certificate), never FAILED, for s in [1e-12, 1]
  on random grasps; spot checks down to 1e-300 behave alike (weights whose ratio
  underflows are clamped to the smallest normal double).  Below s ratios of ~1e-8
  (weight ratios beyond 1/eps) the weighted optimum is numerically the lexicographic
  one (first the nearly disengaged contacts' norm, then the others'), and the forces
  of the well-engaged contacts are only as minimal as Clarabel's tolerance on an
  objective dominated by ``||f_i||^2 / s_i^2`` allows; every answer is still
  certified or verified, never silently wrong.
* Bi-directional contacts (appendix A.3) have no cone: ``f_i`` is free.
* ``Status.CONVERGED`` only for forces passing :func:`flrs_core.result.certify`'s criteria
  (checked inside the kernel, in the same way).  ``Status.INFEASIBLE`` only with a
  certificate ``d`` (6,) that :func:`certificate_quality` accepts: ``d.Q - sum_i c_i
  n_i.W_i^T d > 0`` and ``W_i^T d`` in the polar cone of every contact, up to a relative
  ``CERTIFICATE_TOL`` (the message states the force norm below which the certificate
  rules out every admissible assignment; infinite for an exact certificate).

Warm start: every result of :func:`solve_optimal` answered by the kernel carries its
dual multiplier ``result.dual`` (6,, read-only); pass it (or the result) as
``warm_start`` of the next solve.

Speed: the per-grasp kernel inputs are kept with the grasp (its ``_cache`` slot; a
:class:`flrs_core.Solver` has its own); ndarray inputs go straight to the kernel,
compiled for one signature (float64 1-d arrays of any layout, read-only or not), which
checks their length and finiteness; anything else is checked and converted first. A warm
start equal to the dual of the previous solve on the same grasp (the control-loop case)
reuses that solve's last evaluation, saving one pass over the contacts; the answer meets
the same criteria. The kernel writes each answer into a result slot of its own in a
per-grasp page (:func:`flrs_core._result_pages.paged`: 16 slots at first, doubling with
each new page up to about 64 KB, so that a grasp solved a few times stays small), and
the result's arrays are read-only views of that slot: no allocation per solve (but one
per page). A slot is never written again, so results stay valid for as long as they are
kept; a kept result keeps its page alive.
The first call compiles the kernel (about 10 s) or loads numba's disk cache (about
0.2 s).

>>> import numpy as np
>>> from flrs_core.grasp import Grasp
>>> g = Grasp([[1, 0, 0], [-1, 0, 0]], [[-1, 0, 0], [1, 0, 0]], friction=0.4)
>>> r = solve_optimal(g, np.array([1.0, 1.0, 0, 0, 0, 0]))
>>> (np.round(r.forces, 6) + 0.0).tolist()  # + 0.0: a rounded -1e-17 prints as 0.0, not -0.0
[[-1.25, 0.5, 0.0], [2.25, 0.5, 0.0]]
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from . import _dual_kernel as kern
from . import _frame_kernel as frame_kernel
from . import _grasp_kernel as tables
from . import _model_layout as layout
from . import _result_pages as pages
from . import _validation as v
from . import constants as _constants
from ._grasp_cache import grasp_cache
from .constants import CERTIFICATE_TOL, DEFAULT_TOL
from .constants import RANGE_RTOL as NULL_TOL
from .errors import FLRSInputError
from .grasp import Grasp, contact_model_arrays
from .grasp import _grasp_matrix as grasp_matrix
from .result import (
    METHOD_DTYPE,
    STATUS_DTYPE,
    BatchResult,
    SolveResult,
    Status,
    certify,
)

__all__ = [
    "OptimalResult",
    "BatchResult",
    "solve_optimal",
    "solve_optimal_batch",
    "solve_clarabel",
    "certificate_quality",
    "optimality_gap",
    "kernel_inputs",
    "check_options",
    "clarabel_problem",
    "OPTIMALITY_RTOL",
    "DEFAULT_TOL",
    "CERTIFICATE_TOL",
    "SEED_CONE_SHIFT",
]

# DEFAULT_TOL (the kernel's relative dual-gradient target ``||W F - Q|| <= tol
# max(||Q||, ||F||)``), CERTIFICATE_TOL (a certificate d is accepted when ``v *
# force_scale <= CERTIFICATE_TOL * gamma``, :func:`certificate_quality`),
# OPTIMALITY_RTOL (:func:`optimality_gap`) and NULL_TOL (= RANGE_RTOL: a wrench component
# outside range(W) above it is not rounding) are those of flrs_core.constants.
#: The seed's convergence offset dX [N] ("practical Nakamura").
SEED_CONE_SHIFT = 0.05
#: Largest weight ratio max w / min w for which :func:`solve_clarabel` scales its
#: objective to entries >= 1 (beyond: entries <= 1, see there).
CLARABEL_WEIGHT_SPAN = 1e4
#: Default Newton iteration budget of :func:`solve_optimal`: the plain phase and the
#: continuation take at most 15 + 4 x 8, and the final plain phase the rest (53; with
#: 50 it had 3).  See docs/design.md, "solve_many's hand-offs to Python".
MAX_ITERATIONS = 100
#: Default cone shift [N] (the object itself is the default: an identity test spares the
#: range check on the fast path).
_NO_SHIFT = 0.0

_INF = math.inf
#: Largest ``cone_shift`` [N] accepted (``_validation.MAGNITUDE_LIMIT``, as the wrench).
SHIFT_LIMIT = v.MAGNITUDE_LIMIT
_ndarray = np.ndarray
_F64 = np.dtype(np.float64)
#: Largest ``max_iterations`` (the kernel's counter is an int64).
_IT_MAX = 2**62
_tuple_new = tuple.__new__
_CONVERGED = Status.CONVERGED
_COLD = np.empty(0)  # the kernel's "no warm start"
_COLD.setflags(write=False)
_STATUS = (Status.CONVERGED, Status.NOT_CONVERGED, Status.INFEASIBLE, Status.FAILED)
_MSG_CONVERGED = "minimum-norm forces found (semismooth Newton on the dual); certified"
_MSG_INFEASIBLE = "no admissible forces produce this wrench; certificate verified"
_STATUS_VALUES = np.array([st.value for st in _STATUS], dtype=STATUS_DTYPE)


#: The exact solvers' result type: a :class:`~flrs_core.result.SolveResult`, whose
#: ``dual`` (6,) is the Lagrange multiplier ``l`` of ``W F = Q`` for kernel answers
#: (None when Clarabel answered): pass it as ``warm_start`` to the next solve.
OptimalResult = SolveResult


# ----------------------------------------------------------------------------------
# Per-grasp data, computed once and cached (weakly: it dies with the grasp).
# ----------------------------------------------------------------------------------
class _GraspData:
    """The exact solver's per-grasp inputs (:func:`kernel_inputs`): the paged model of
    :func:`flrs_core._grasp_kernel.exact_setup` and what is kept beside it.  The tables
    are read-only views of the model, made when first asked for (a grasp that is new
    every tick asks for none of them)."""

    __slots__ = (
        "m",
        "rank_deficient",
        "soft",
        "page",
        "weighted",
        "clarabel",
        "uniform",
        "upage",
        "_first",
        "_static",
        "_inputs",
        "_basis",
        "__weakref__",
    )
    m: int
    rank_deficient: bool
    soft: bool  # some contact has torsional friction: results carry torques
    page: _Page  # the paged model of the default weights and its result slots
    weighted: tuple[Any, Any, Any]  # (weights key, model, page), or three Nones
    clarabel: _ClarabelProblem | None
    uniform: np.ndarray | None
    upage: _Page | None
    _first: np.ndarray  # the first paged model (its head: the model, see ``model``)
    _static: np.ndarray | None  # read-only view of that head
    _inputs: tuple  # (grasp buffer, bidirectional, lo, hi, gamma, size): for range_basis
    _basis: np.ndarray | None

    def _table(self, start: int, stop: int) -> np.ndarray:
        """Read-only view of the model's entries ``[start, stop)``."""
        ro = self._static
        if ro is None:
            ro = self._first[: layout.model_size(self.m)]
            ro.flags.writeable = False
            self._static = ro
        return ro[start:stop]

    @property
    def shape(self) -> tuple[int, int]:
        """``(m, 3)``, the forces' shape."""
        return (self.m, 3)

    @property
    def model(self) -> np.ndarray:
        """The packed model (:func:`flrs_core._grasp_kernel.pack_model`): the head of the
        first paged model, without a page (the kernel's entry refuses it)."""
        return self._first[: layout.model_size(self.m)]

    @property
    def geo(self) -> np.ndarray:
        """(m, ``GEO_COLUMNS``) the geometry table (``p`` in the grasp's frame, unit inward
        ``n``, ``mu``, kind, engagement ``s``, the contact model's columns)."""
        m = self.m
        return self._table(layout.O_GEO, layout.O_GEO + layout.GEO_COLUMNS * m).reshape(m, -1)

    @property
    def winv(self) -> np.ndarray:
        """(m,) default inverse weights ``(s_i / max s)^2``."""
        o = layout.O_GEO + layout.GEO_COLUMNS * self.m
        return self._table(o, o + self.m)

    @property
    def pnull(self) -> np.ndarray:
        """(6, 6) projector onto the wrenches the engaged contacts cannot produce."""
        return self._table(layout.O_PNULL, layout.O_PNULL + 36).reshape(6, 6)

    @property
    def center(self) -> np.ndarray:
        """(3,) [m] the centre of the grasp's frame (:mod:`flrs_core.frame`)."""
        return self._table(layout.O_CX, layout.O_CX + 3)

    @property
    def length(self) -> float:
        """[m] the length of the grasp's frame."""
        return float(self._first[layout.O_L])

    @property
    def sqrt_ncone(self) -> float:
        """The square root of the number of engaged cone contacts."""
        return math.sqrt(self._first[layout.O_NCONE])

    @property
    def lo_norm(self) -> float:
        """``||lo||`` [N] over the engaged cone contacts (the contact model)."""
        return float(self._first[layout.O_LONORM])

    @property
    def uses_model(self) -> bool:
        """Whether some engaged contact has force bounds or torsional friction."""
        return bool(self._first[layout.O_EXT] > 0.0)

    @property
    def bidirectional(self) -> np.ndarray:
        """(m,) read-only bool, the grasp's bi-directional flags (disengaged ones are
        CONTACT_OFF in the kernel; like friction_margin() they report +inf)."""
        return self._inputs[1]

    @property
    def range_basis(self) -> np.ndarray:
        """(6, rank) orthonormal basis of range(W_e), the engaged contacts' grasp matrix in
        the grasp's frame: the first columns of :func:`flrs_core._grasp_kernel.model_tables`'s
        ``U`` (made on first use, for Clarabel, by the tables' own call)."""
        if self._basis is None:
            buf, b, lo, hi, gamma, size = self._inputs
            m = self.m
            P, N = buf[: 3 * m].reshape(m, 3), buf[3 * m : 6 * m].reshape(m, 3)
            mu, s = buf[6 * m : 7 * m], buf[7 * m :]
            basis = tables.exact_tables(P, N, mu, s, b, lo, hi, gamma, size, 1)[3]
            basis.setflags(write=False)
            self._basis = basis
        return self._basis

    @property
    def engaged(self) -> np.ndarray:
        """(m,) bool, the contacts that carry force (kind not CONTACT_OFF)."""
        return self.geo[:, 7] != layout.CONTACT_OFF


def _dual_newton(*args):
    """First call: load (or compile) the kernel, then let it answer every later call."""
    global _dual_newton
    _dual_newton = pages.dual_newton()
    return _dual_newton(*args)


def _dual_newton_unchecked(*args):
    """The same kernel without numba's type dispatch (:func:`pages.dual_newton_unchecked`):
    only for arguments of exactly the kernel's types (see :func:`solve_optimal`)."""
    global _dual_newton_unchecked
    _dual_newton_unchecked = pages.dual_newton_unchecked()
    return _dual_newton_unchecked(*args)


def kernel_inputs(grasp: Grasp) -> _GraspData:
    """Per-grasp inputs of the kernel, built once and kept with the grasp (``_cache``).

    Returns an object with ``geo`` (m, 9) (``p`` in the grasp's frame, unit inward
    ``n``, ``mu``, kind, engagement ``s``), ``winv`` (m,) default inverse weights
    ``(s_i / max s)^2``, ``pnull`` (6, 6) projector onto wrenches that the engaged
    contacts cannot produce (``I - W_e W_e^+``), ``rank_deficient`` and ``range_basis``
    (6, r), an orthonormal basis of range(W_e), and the frame's ``center`` (3,) [m] and
    ``length`` [m]: every table is in the grasp's frame (:mod:`flrs_core.frame`).
    """
    cache = grasp_cache(grasp)  # (a Grasp's slot: these tables die with it)
    data = cache.get("exact_tables")
    if data is None:
        if not isinstance(grasp, Grasp):
            raise FLRSInputError("grasp", f"expected a flrs_core.Grasp, got {type(grasp).__name__}")
        data = cache["exact_tables"] = _new_grasp_data(grasp)
    return data


def _new_grasp_data(grasp: Grasp) -> _GraspData:
    """One compiled call (:func:`flrs_core._grasp_kernel.exact_setup`) on the grasp's own
    buffer; point contacts without bounds pass the defaults lo 0, hi inf, gamma 0."""
    buf, b, scale = grasp._buf, grasp._bidirectional, grasp._scale
    lo, hi, gamma = contact_model_arrays(grasp)
    pm, rank = tables.exact_setup(buf, b, lo, hi, gamma, scale, pages.FIRST_PAGE_SLOTS)
    data = _GraspData()
    data.m = m = grasp._m
    data.soft = soft = grasp._soft  # (the torques' view for soft contacts only)
    data.rank_deficient = rank < 6
    data.page = _Page(pm, m, pages.FIRST_PAGE_SLOTS, soft)
    data.weighted = (None, None, None)
    data.clarabel = data.uniform = data.upage = data._static = data._basis = None
    data._first = pm
    data._inputs = (buf, b, lo, hi, gamma, scale)
    return data


class _Page:
    """A paged model (:func:`flrs_core._result_pages.paged`) and its result slots.

    ``page[0]`` is the model the kernel writes into; ``page[1]`` .. ``page[5]`` are
    read-only views of all its slots' forces (n, m, 3), margins (n, m), duals (n, 6),
    certificates (n, 6) and torques (n, m) (None unless ``soft``: only soft contacts
    report theirs), made when first indexed (the offsets of
    :func:`flrs_core._model_layout._page_layout`, relative to the page's slots).
    :meth:`answer` takes one slot's views straight from one read-only view of the page:
    a grasp that is new every tick makes those and no others."""

    __slots__ = ("model", "m", "n", "soft", "_ro", "_views")

    def __init__(self, model: np.ndarray, m: int, n: int, soft: bool):
        self.model = model
        self.m = m
        self.n = n
        self.soft = soft
        ro = model[layout.model_size(m) + layout.PAGE_HEADER :]
        ro.flags.writeable = False
        self._ro = ro
        self._views: tuple | None = None

    def answer(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Read-only views of slot ``k``'s forces (m, 3), margins (m,) and dual (6,).

        Slot 0 (the only one a grasp that is new every tick uses) is sliced straight from
        the page; a later slot indexes the page-wide views, made once per page."""
        views = self._views
        if views is None:
            if k != 0:
                return self[1][k], self[2][k], self[3][k]
            m = self.m
            ro = self._ro
            f = 3 * m * self.n
            d = 4 * m * self.n
            return ro[: 3 * m].reshape(m, 3), ro[f : f + m], ro[d : d + 6]
        return views[0][k], views[1][k], views[2][k]

    def slot(self, k: int) -> tuple:
        """Slot ``k``'s ``(forces, margins, dual, certificate, torques or None)``, views."""
        ro, m, n = self._ro, self.m, self.n
        c = 4 * m * n + 6 * (n + k)
        t = 4 * m * n + 12 * n + m * k
        return (*self.answer(k), ro[c : c + 6], ro[t : t + m] if self.soft else None)

    def __getitem__(self, i: int):
        if i == 0:
            return self.model
        views = self._views
        if views is None:
            ro, m, n = self._ro, self.m, self.n
            g, d = 3 * m * n, 4 * m * n
            c, t = d + 6 * n, d + 12 * n
            views = self._views = (
                ro[:g].reshape(n, m, 3),
                ro[g:d].reshape(n, m),
                ro[d:c].reshape(n, 6),
                ro[c:t].reshape(n, 6),
                ro[t:].reshape(n, m) if self.soft else None,
            )
        return views[i - 1]


# ----------------------------------------------------------------------------------
# Boundary checks (slow paths; the fast path accepts float64 C-contiguous arrays).
# ----------------------------------------------------------------------------------
def _check_wrench(wrench, name="wrench"):
    return v.real_array(wrench, name, shape=(6,), limit=v.MAGNITUDE_LIMIT)


def _check_shift(cone_shift):
    """``cone_shift`` [N]: finite, in ``[0, SHIFT_LIMIT]`` (a larger apex shift would make
    the forces themselves overflow)."""
    return v.real_scalar(cone_shift, "cone_shift", low=0.0, high=SHIFT_LIMIT)


def _inverse_weights(data, weights):
    """Kernel inverse weights for ``weights`` (m,) positive (None: all 1)."""
    if weights is None:
        return data.winv
    wt = v.real_array(weights, "weights", shape=(data.m,))
    if np.any(wt <= 0.0):
        i = int(np.flatnonzero(wt <= 0.0)[0])
        raise FLRSInputError("weights", f"must be > 0 for every contact; contact {i} has {wt[i]}")
    return tables.inverse_weights(data.geo[:, 8], wt, data.geo[:, 7])


def _weighted(data, weights):
    """``(key, model, page)`` for ``weights`` (m,) (the last weighted one is cached)."""
    winv = _inverse_weights(data, weights)
    key = winv.tobytes()
    w = data.weighted  # read once: another thread may replace it
    if w[0] != key:
        model = _repack(data, winv)
        w = data.weighted = (key, model, _new_page(model, soft=data.soft))
    return w


class _Rows:
    """A batch's output rows in the role of a page's slots (:meth:`_Page.slot`)."""

    __slots__ = ("arrays",)

    def __init__(self, *arrays):
        self.arrays = arrays  # forces (k, m, 3), margins, duals, certificates, torques

    def slot(self, j: int) -> tuple:
        return tuple(a[j] for a in self.arrays)


def _new_page(model, n_slots=pages.FIRST_PAGE_SLOTS, soft=True) -> _Page:
    """A copy of ``model`` with a fresh page of ``n_slots`` result slots (torques None
    unless ``soft``: only soft contacts report theirs)."""
    return _Page(pages.paged(model, n_slots), int(model[layout.O_M]), n_slots, soft)


def _renew(data, page):
    """Replace the full ``page`` of ``data`` with a fresh one (scratch kept), and return it."""
    new = _new_page(page[0], pages.next_page_slots(page[0]), data.soft)
    w = data.weighted  # read once: another thread may replace it
    if data.page is page:
        data.page = new
    elif w[2] is page:
        data.weighted = (w[0], w[1], new)
    elif data.upage is page:
        data.upage = new
    return new


def _solve_paged(data, page, wrench, l0, cone_shift, max_iterations, tol):
    """The kernel on ``page``, renewed when full: ``(page, code, it, res, slot)``."""
    code, it, res, k = _dual_newton(page[0], wrench, l0, cone_shift, max_iterations, tol)
    if k == layout.NO_SLOT:
        page = _renew(data, page)
        code, it, res, k = _dual_newton(page[0], wrench, l0, cone_shift, max_iterations, tol)
    if k < 0:  # pragma: no cover - a fresh page always has a slot
        raise RuntimeError(f"flrs_core.exact: the kernel found no result slot (code {k})")
    return page, code, it, res, k


def _check_warm(warm_start):
    """The kernel's start: a (6,) dual, from an array or a result carrying ``.dual``, or
    the empty ``_COLD`` (None, or a result without a dual, e.g. answered by Clarabel)."""
    if warm_start is None:
        return _COLD
    dual = (
        warm_start
        if isinstance(warm_start, np.ndarray)
        else getattr(warm_start, "dual", warm_start)
    )
    if dual is None:
        return _COLD
    return v.real_array(dual, "warm_start", shape=(6,))


def _check_shift_below_ceilings(data, c):
    """FLRSInputError when the apex shift ``c s_i`` of an engaged cone contact exceeds its
    ``max_normal_force``: that contact would have no admissible force at all."""
    geo = data.geo
    cone = geo[:, 7] == layout.CONTACT_CONE
    bad = np.flatnonzero(cone & ~(c * geo[:, 8] <= geo[:, layout.G_HI]))
    if bad.size:
        i = int(bad[0])
        raise FLRSInputError(
            "cone_shift",
            f"cone_shift {c!r} N times the engagement of contact {i} ({geo[i, 8]!r}) exceeds "
            f"its max_normal_force {geo[i, layout.G_HI]!r} N: no normal force is admissible",
        )


def _check_limits(max_iterations, tol):
    it = v.integer(max_iterations, "max_iterations", low=0, high=_IT_MAX)
    t = v.real_scalar(tol, "tol", low=0.0, high=1e-3, low_inclusive=False)
    return it, t


def check_options(
    grasp: Grasp,
    *,
    cone_shift: float = _NO_SHIFT,
    weights: ArrayLike | None = None,
    warm_start: Any = None,
    max_iterations: int = MAX_ITERATIONS,
    tol: float = DEFAULT_TOL,
    **others: Any,
) -> None:
    """Check the option values of :func:`solve_optimal` / :func:`solve_clarabel` for
    ``grasp`` once (a :class:`flrs_core.Solver` does, at set-up), as the solve checks
    them: raises FLRSInputError naming the first bad one.  A bool ``warm_start`` (the
    Solver's on/off) passes; ``others`` are left to the solve."""
    data = kernel_inputs(grasp)
    c = _check_shift(cone_shift)
    if data.uses_model:
        _check_shift_below_ceilings(data, c)
    _inverse_weights(data, weights)
    if type(warm_start) is not bool:
        _check_warm(warm_start)
    _check_limits(max_iterations, tol)


def certificate_quality(grasp: Grasp, wrench, certificate, cone_shift: float = 0.0):
    """Check a Farkas certificate of infeasibility.

    ``d`` proves that no forces ``f_i in C_i`` (shifted cones; ``R^3`` for bi-directional
    contacts, ``{0}`` for disengaged ones) produce ``Q`` when ``y_i = W_i^T d`` lies in
    the polar of every cone and ``gamma = d.Q - sum_i c s_i n_i.y_i > 0``.  With the
    contact model (force bounds, soft fingers) the admissible set is no longer a cone:
    ``gamma = d.Q - sum_i sigma_i`` with ``sigma_i`` the support function of contact i's
    set at ``G_i^T d`` (finite only where a ceiling bounds it; the part of ``G_i^T d``
    in an unbounded set's recession cone counts in ``v`` instead), so ``gamma > 0`` with
    ``v = 0`` is ``d.Q > sup {d.(W F + T tau) : admissible}`` (see
    :func:`flrs_core._dual_kernel.certificate_quality` and :mod:`flrs_core.model`).

    Parameters
    ----------
    grasp : Grasp
    wrench : (6,) Q [N, N m]
    certificate : (6,) d
    cone_shift : float [N]

    Returns
    -------
    valid : bool, ``gamma > 0`` and ``(v - r) * force_scale <= CERTIFICATE_TOL * gamma``,
        ``r = sqrt(3 m) eps |d_f|_inf`` the rounding of ``d`` itself in the object frame
        (for a grasp far from the origin ``d_f`` is mostly ``c x d_m``; ``r`` is
        negligible near it).
    gamma : float
    v : float, ``sqrt(sum_i dist(y_i, polar_i)^2)`` (0 for an exact certificate).
    bound : float [N], every admissible assignment has ``||F - C|| >= gamma / v``, C
        the apex forces ``c s_i n_i`` (``inf`` when ``v = 0``).
    """
    data = kernel_inputs(grasp)
    Q = _check_wrench(wrench)
    d = v.real_array(certificate, "certificate", shape=(6,))
    c = _check_shift(cone_shift)
    return _certificate_verdict(data, Q, d, c)


#: An answer is shown optimal when its weighted objective ``p(F) = 1/2 sum_i w_i ||f_i||^2``
#: exceeds the dual bound ``g(l)`` of its multiplier by at most OPTIMALITY_RTOL of
#: ``p(F)`` (rounding of the comparison included): every admissible assignment has
#: ``p >= g(l)`` (weak duality), so the weighted norm is then within OPTIMALITY_RTOL / 2
#: of the minimum (relative).  See :func:`optimality_gap`.
OPTIMALITY_RTOL = _constants.OPTIMALITY_RTOL


def _dual_forces(data, winv, c, ln):
    """``(F(l), y, s(l), y_s)`` in the grasp's frame for a multiplier ``ln`` (6,) there:
    ``y_i = W_i^T l = l_f + l_m x q_i`` (m, 3) and ``f_i(l) = c s_i n_i + Pi_K(y_i / w_i -
    c s_i n_i)`` (``R^3`` for bi-directional contacts, 0 for disengaged ones): the
    minimizer of the Lagrangian (:mod:`flrs_core._dual_kernel`, "Dual").  Contacts that
    use the contact model take the projection onto their set
    (:func:`flrs_core._dual_kernel.model_projection`), with the scaled torsions ``s``
    (m,) and their multipliers ``y_s = gamma'' n_i.l_m`` (m,) (0 for point contacts)."""
    geo = data.geo
    P, N, mu, kind, s = geo[:, 0:3], geo[:, 3:6], geo[:, 6], geo[:, 7], geo[:, 8]
    y = ln[:3][None, :] + np.cross(ln[3:][None, :], P)
    z = y * winv[:, None]
    F = np.where((kind == layout.CONTACT_FREE)[:, None], z, 0.0)
    ext = (geo[:, layout.G_EXT] != 0.0) & (kind != layout.CONTACT_OFF)
    cone = (kind == layout.CONTACT_CONE) & ~ext
    if np.any(cone):
        apex = (c * s[cone])[:, None] * N[cone]
        zc = z[cone] - apex
        zn = np.sum(zc * N[cone], axis=1)
        zt = zc - zn[:, None] * N[cone]
        t = np.linalg.norm(zt, axis=1)
        m_ = mu[cone]
        inside = t <= m_ * zn
        polar = m_ * t <= -zn
        a = (zn + m_ * t) / (1.0 + m_ * m_)
        with np.errstate(invalid="ignore", divide="ignore"):
            edge = a[:, None] * N[cone] + (a * m_ / np.where(t > 0.0, t, 1.0))[:, None] * zt
        proj = np.where(inside[:, None], zc, np.where(polar[:, None], 0.0, edge))
        F[cone] = apex + proj
    ys = geo[:, layout.G_GAMMA] * (N @ ln[3:])
    sv = np.zeros(data.m)
    for i in np.flatnonzero(ext):
        if kind[i] == layout.CONTACT_FREE:
            F[i] = kern.ball_projection(geo[i, layout.G_HI], np.ascontiguousarray(z[i]))[0]
            continue
        F[i], sv[i], _ = kern.model_projection(
            mu[i],
            c * s[i],
            geo[i, layout.G_LO],
            geo[i, layout.G_HI],
            geo[i, layout.G_GAMMA],
            np.ascontiguousarray(N[i]),
            np.ascontiguousarray(z[i]),
            ys[i] * winv[i],
        )
    return F, y, sv, ys


def _gap(data, winv, c, Qn, F, ln, torques=None):
    """``(p(F), g(l), rounding bound of p - g)`` in the grasp's frame (Qn, ln there);
    ``torques`` (m,) [N m] of soft contacts (None: 0), in the objective as
    ``(tau_i / gamma_i)^2``."""
    on = data.engaged
    w = np.zeros(data.m)
    w[on] = 1.0 / winv[on]
    Fl, y, sl, ys = _dual_forces(data, winv, c, ln)
    st = np.zeros(data.m)
    if torques is not None:
        kg = data.geo[:, layout.G_GAMMA] * data.length  # gamma [m]
        soft = kg > 0.0
        st[soft] = np.asarray(torques, dtype=np.float64)[soft] / kg[soft]
    pt = 0.5 * w * (np.sum(F * F, axis=1) + st * st)
    gt = 0.5 * w * (np.sum(Fl * Fl, axis=1) + sl * sl) - np.sum(y * Fl, axis=1) - ys * sl
    lq = float(ln @ Qn)
    p = float(np.sum(pt))
    g = lq + float(np.sum(gt[on]))
    terms = (
        abs(lq)
        + float(np.sum(pt))
        + float(np.sum(np.abs(gt[on])))
        + float(np.sum(np.abs(y * Fl)))
        + float(np.sum(np.abs(ys * sl)))
    )
    return p, g, 4.0 * (data.m + 6) * frame_kernel.EPS * terms


def optimality_gap(grasp: Grasp, wrench, forces, dual, cone_shift: float = 0.0, weights=None):
    """Are ``forces`` shown to be the minimum-norm optimum by the multiplier ``dual``?

    Weak duality: for every multiplier ``l`` (6,) and every admissible F (``W F = Q``,
    ``f_i`` in the shifted cones), ``p(F) = 1/2 sum_i w_i ||f_i||^2 >= g(l)``, the Lagrange
    dual function of :mod:`flrs_core._dual_kernel`.  So ``p(F) - g(l)`` bounds how far F
    is from the optimum: its weighted norm exceeds the minimum by at most
    ``(p - g) / (2 p)`` relative (and ``||F - F*||_w^2 <= 2 (p - g)`` up to F's own
    residual).  Evaluated in the grasp's frame (:mod:`flrs_core.frame`).

    Parameters
    ----------
    grasp : Grasp.  wrench : (6,) [N, N m].  forces : (m, 3) [N].
    dual : (6,) multiplier ``l`` of ``W F = Q`` (object frame), e.g. ``result.dual``.
    cone_shift, weights : as :func:`solve_optimal`.

    Returns
    -------
    verified : bool, ``p - g + rounding <= OPTIMALITY_RTOL p`` (or F = 0 and Q = 0).
    relative_gap : float, ``(p - g) / p`` (0 when p = 0).
    """
    data = kernel_inputs(grasp)
    Q = _check_wrench(wrench)
    F = v.real_array(forces, "forces", shape=(data.m, 3))
    d = v.real_array(dual, "dual", shape=(6,))
    c = _check_shift(cone_shift)
    return _optimality(data, _inverse_weights(data, weights), c, Q, F, d)


def _optimality(data, winv, c, Q, F, dual, torques=None):
    """:func:`optimality_gap` for checked inputs; ``dual`` in the object frame (None:
    nothing is shown); ``torques`` (m,) [N m] of soft contacts, None for 0."""
    if dual is None:
        return False, math.inf
    Qn = _in_frame(data, Q)
    ln = frame_kernel.dual_to_frame(data.center, data.length, np.array(dual, dtype=np.float64))
    with np.errstate(over="ignore", invalid="ignore"):
        p, g, err = _gap(data, winv, c, Qn, np.asarray(F, dtype=np.float64), ln, torques)
    if not (math.isfinite(p) and math.isfinite(g)):
        return False, math.inf
    if p == 0.0:
        return bool(g >= -err), 0.0
    rel = (p - g) / p
    return bool(p - g + err <= OPTIMALITY_RTOL * p), float(rel)


def _in_frame(data, Q):
    """The wrench Q (6,) in the grasp's frame (:mod:`flrs_core.frame`)."""
    return frame_kernel.to_frame(data.center, data.length, np.array(Q, dtype=np.float64))[0]


def _force_scale(data, Q, c):
    """``max(||Q''||, c sqrt(n_cone), ||lo||, 1e-300)``: the force scale of the null-space
    test (the kernel's ``fscale0``), for Q float64 (6,) in the object frame (``Q''`` in the
    grasp's), shift c and the minimum normal forces lo.  (The certificate test's is
    :func:`_dual_kernel.certificate_verdict`'s, whose norm may differ in the last bit.)"""
    return max(math.hypot(*_in_frame(data, Q).tolist()), c * data.sqrt_ncone, data.lo_norm, 1e-300)


def _certificate_verdict(data, Q, d, c):
    """:func:`certificate_quality` for checked inputs: ``Q``, ``d`` float64 (6,), ``c`` float."""
    # fresh C-contiguous copies: one compiled version of the test serves every layout.
    # d in the object frame carries the rounding of its force part, d_f = d''_f + c x d_m
    # (for a grasp far from the origin mostly c x d_m): the test accepts d when the
    # certificate it rounds (the one the kernel verified in the grasp's frame) can pass.
    valid, gamma, viol = kern.certificate_verdict(
        data.model, c, np.array(Q, dtype=np.float64), np.array(d, dtype=np.float64)
    )
    bound = math.inf if viol == 0.0 else gamma / viol
    return bool(valid), float(gamma), float(viol), float(bound)


def _readonly(a):
    a.setflags(write=False)
    return a


# ----------------------------------------------------------------------------------
# The fast exact solver.
# ----------------------------------------------------------------------------------
def solve_optimal(
    grasp: Grasp,
    wrench,
    *,
    cone_shift: float = _NO_SHIFT,
    weights=None,
    warm_start=None,
    max_iterations: int = MAX_ITERATIONS,
    tol: float = DEFAULT_TOL,
):
    """Minimum-norm admissible contact forces, eqs. (2.30)-(2.32), by dual semismooth Newton.

    Parameters
    ----------
    grasp : Grasp
    wrench : (6,) array_like, Q = (force [N], moment [N m]) at the object origin, every
        component finite and of magnitude <= 1e50 (``_validation.MAGNITUDE_LIMIT``, as
        :func:`flrs_core.solve`; the kernel checks it).
    cone_shift : float in [0, 1e50] [N] (``SHIFT_LIMIT``), inward apex shift c (contact i:
        ``f_i - c s_i n_i`` in its cone); the seed's practical value is
        ``SEED_CONE_SHIFT = 0.05``.
    weights : (m,) positive, optional, norm weights (objective ``1/2 sum w_i ||f_i||^2``
        with ``w_i = weights_i / s_i^2``); default all 1.
    warm_start : (6,) dual multiplier or a previous :class:`OptimalResult`, optional.
    max_iterations : int, Newton iterations before falling back to Clarabel.
    tol : float, relative ``||W F - Q||`` target of the Newton iteration.

    Returns
    -------
    OptimalResult
        ``method`` "optimal" (or "clarabel" when the fallback answered, ``fallbacks`` 1),
        ``forces`` (m, 3) [N] object frame, ``dual`` (6,), ``certificate`` (6,) when
        infeasible.  For INFEASIBLE results ``forces`` is the kernel's last admissible
        iterate, which does not produce Q.

    Raises
    ------
    FLRSInputError
        naming the argument (grasp, wrench, cone_shift, weights, warm_start,
        max_iterations, tol) that is malformed or not finite.

    Examples
    --------
    >>> from flrs_core.grasp import SEED_GRASPS
    >>> r = solve_optimal(SEED_GRASPS[3], np.array([0.0, -1.0, 0, 0, 0, 0]))
    >>> r.status.value, r.method
    ('converged', 'optimal')
    """
    # the grasp's tables, when it has them (its _cache is None until first used; a
    # test, not a caught exception: a new grasp every tick is the common case)
    cache = getattr(grasp, "_cache", None)
    data = None if cache is None else cache.get("exact_tables")
    if data is None:
        data = kernel_inputs(grasp)
    if type(wrench) is not _ndarray:
        wrench = _check_wrench(wrench)
    if cone_shift is not _NO_SHIFT and not (
        type(cone_shift) is float and 0.0 <= cone_shift <= SHIFT_LIMIT
    ):
        cone_shift = _check_shift(cone_shift)
    page = data.page if weights is None else _weighted(data, weights)[2]
    if warm_start is None:
        l0 = _COLD
    elif type(warm_start) is SolveResult and type(d := warm_start.dual) is _ndarray and d.size:
        l0 = d  # a previous result's dual, as it is (the kernel checks it)
    else:
        l0 = _warm_dual(warm_start)
    if (max_iterations is not MAX_ITERATIONS or tol is not DEFAULT_TOL) and not (
        type(max_iterations) is int
        and type(tol) is float
        and 0 <= max_iterations <= _IT_MAX
        and 0.0 < tol <= 1e-3
    ):
        max_iterations, tol = _check_limits(max_iterations, tol)
    if (
        (wrench.dtype is _F64 or wrench.dtype == _F64)
        and wrench.ndim == 1
        and (l0 is _COLD or (l0.ndim == 1 and (l0.dtype is _F64 or l0.dtype == _F64)))
    ):  # float64 1-d (by identity, else equality: an unpickled array has its own dtype)
        code, it, res, k = _dual_newton_unchecked(
            page.model, wrench, l0, cone_shift, max_iterations, tol
        )
    else:
        wrench, l0, code, it, res, k = _kernel_solve(
            page.model, wrench, l0, warm_start, cone_shift, max_iterations, tol
        )
    if k < 0:  # the page is full: once per page, the checked call renews it
        page, code, it, res, k = _solve_paged(
            data, page, wrench, l0, cone_shift, max_iterations, tol
        )
    if code == 0:  # layout.CODE_CONVERGED
        return _converged(data, page, k, it, res)
    return _finish_slow(
        grasp, data, wrench, cone_shift, weights, warm_start, code, it, res, page, k
    )


def _warm_dual(warm_start):
    """The kernel's start from ``warm_start`` (not None): an ndarray as it is (the kernel
    checks its length and finiteness), a result's dual, else :func:`_check_warm`."""
    if type(warm_start) is SolveResult:  # a previous result: start from its dual
        l0 = warm_start.dual
        if l0 is None:
            return _COLD
        if type(l0) is _ndarray and l0.size:
            return l0
        return v.real_array(l0, "warm_start", shape=(6,))
    if type(warm_start) is _ndarray and warm_start.size:
        return warm_start
    return _check_warm(warm_start)


def _kernel_solve(model, wrench, l0, warm_start, cone_shift, max_iterations, tol):
    """The kernel call through numba's dispatcher, for inputs that are not float64 1-d
    arrays (the common case calls the entry directly, in :func:`solve_optimal`):
    ``(wrench, l0, code, it, res, slot)``.  The dispatcher raises TypeError for another
    dtype or ndim; then the inputs are checked and converted (and returned, for the
    callers that go on with them).  The kernel checks the wrench's and warm start's
    length and finiteness itself (``CODE_BAD_INPUT``)."""
    try:
        out = _dual_newton(model, wrench, l0, cone_shift, max_iterations, tol)
    except TypeError:  # another dtype or ndim
        wrench = _check_wrench(wrench)
        l0 = _check_warm(warm_start)
        out = _dual_newton(model, wrench, l0, cone_shift, max_iterations, tol)
    return (wrench, l0, *out)


def _converged(data, page, k, it, res) -> SolveResult:
    """The result of a converged kernel solve in slot ``k`` of ``page``: read-only views
    of the slot (the soft fingers' torques too when the grasp has them)."""
    views = page._views  # (the page-wide views once made, else the slot's own slices)
    F, margins, dual = page.answer(k) if views is None else (views[0][k], views[1][k], views[2][k])
    fields: tuple = (
        F,
        _CONVERGED,
        _MSG_CONVERGED,
        "optimal",
        it,
        res,
        margins,
        "optimal",
        None,
        None,
        0,
        None,
        dual,
        True,
    )
    if data.soft:
        fields += (page[5][k], math.nan)
    return _tuple_new(SolveResult, fields)


def _finish_slow(grasp, data, wrench, cone_shift, weights, warm_start, code, it, res, page, k):
    """Infeasible answers, and the Clarabel fallback for kernel failures, from the
    kernel's answer in slot ``k`` of ``page`` (code, iterations, residual): its forces,
    margins, dual, certificate and torques (reported for soft contacts)."""
    F, margins, dual, cert, tau = page.slot(k)
    cert = cert.copy()
    tau = tau if data.soft else None
    if code == layout.CODE_BAD_INPUT:
        _check_wrench(wrench)  # raise, naming the argument that is not finite or too large
        _check_warm(warm_start)
        _check_shift_below_ceilings(data, cone_shift)
        raise FLRSInputError("wrench", f"must be finite, got {wrench!r}")  # pragma: no cover
    if code == layout.CODE_INFEASIBLE:
        # The kernel accepted the certificate; the same test again, from the certificate
        # alone, on the default model (weights do not change feasibility).  The inputs
        # are the kernel's own: float64 (6,) wrench and certificate, float shift.
        valid, gamma, viol, bound = _certificate_verdict(data, wrench, cert, cone_shift)
        if valid:
            msg = (
                f"{_MSG_INFEASIBLE} (d.Q - support terms = {gamma:.3g}; rules out every "
                f"admissible assignment with ||F - C|| < {bound:.3g} N)"
            )
            return _tuple_new(
                SolveResult,
                (
                    _readonly(F),
                    Status.INFEASIBLE,
                    msg,
                    "optimal",
                    it,
                    res,
                    _readonly(margins),
                    "optimal",
                    _readonly(cert),
                    None,
                    0,
                    None,
                    _readonly(dual),
                    False,
                    tau,
                ),
            )
        why = "its infeasibility certificate did not verify"
    elif code == layout.CODE_NOT_CONVERGED:
        why = f"no convergence in {it} iterations (residual {res:.3g})"
    else:
        why = f"numerical failure after {it} iterations"
    r = _uniform_certificate(grasp, data, wrench, cone_shift, weights)
    if r is not None:
        return r
    fb = solve_clarabel(grasp, wrench, cone_shift=cone_shift, weights=weights)
    if fb.dual is not None and fb.status is not Status.INFEASIBLE:
        r = _refine(data, wrench, cone_shift, weights, fb, why)
        if r is not None:
            return r
    return SolveResult(
        fb.forces,
        fb.status,
        f"optimal kernel: {why}; answered by clarabel: {fb.message}",
        "clarabel",
        fb.iterations,
        fb.residual,
        fb.friction_margin,
        "optimal",
        fb.certificate,
        None,
        1,
        None,
        fb.dual,
        fb.optimal_verified,
        fb.tau,
    )


#: Newton iterations of the refinement from Clarabel's multiplier (:func:`_refine`).
REFINE_ITERATIONS = MAX_ITERATIONS


def _refine(data, wrench, cone_shift, weights, fb, why):
    """The dual kernel again, started from Clarabel's multiplier ``fb.dual``: from a point
    that close to the optimum semismooth Newton converges in a few steps where it could
    not from its own start, and its answer meets the kernel's criteria (certified, and
    the dual gradient ``W F(l) - Q`` within ``DEFAULT_TOL``, or within the certify
    residual at its rounding floor: the KKT conditions, so the minimum norm).  Run on a
    copy of the model, so that the reuse record of the next solve
    (:mod:`flrs_core._dual_kernel`, "Reuse") is what it would be without the fallback
    (``solve_batch`` equals looped ``solve``).  None if it does not converge."""
    model = data.page[0] if weights is None else _weighted(data, weights)[1]
    page = _new_page(model, 1)
    code, it, res, k = _dual_newton(
        page[0],
        np.ascontiguousarray(wrench, dtype=np.float64),
        np.array(fb.dual, dtype=np.float64),
        float(cone_shift),
        REFINE_ITERATIONS,
        DEFAULT_TOL,
    )
    if code != layout.CODE_CONVERGED or k < 0:
        return None
    msg = (
        f"optimal kernel: {why}; answered by clarabel ({fb.message.split(';')[0]}), refined "
        f"by the kernel from its multiplier in {it} iterations: minimum-norm forces, certified"
    )
    return SolveResult(
        page[1][k],
        Status.CONVERGED,
        msg,
        "clarabel",
        fb.iterations + it,
        res,
        page[2][k],
        "optimal",
        None,
        None,
        1,
        None,
        page[3][k],
        True,
        page[5][k] if data.soft else None,
    )


def _repack(data, winv):
    """The kernel model of the grasp behind ``data`` with inverse weights ``winv`` (m,):
    the same tables, tolerances and frame, other weights."""
    return tables.pack_model(
        data.geo, winv, data.pnull, data.bidirectional, data.center, data.length
    )


def _uniform_certificate(grasp, data, wrench, cone_shift, weights):
    """An infeasibility proof from the same grasp with uniform weights, or None.

    Very uneven engagements or weights (ratios ``s_i / s_j`` below ~1e-3) can make the
    dual optimum grow like ``1 / s_min^2`` (a nearly disengaged contact that must carry
    load), beyond what the dual iteration resolves.  Feasibility does not depend on the
    weights (and with ``cone_shift`` 0 not on the engagements either), so a certificate
    found with every engaged weight 1, a well-conditioned dual, also proves this problem
    infeasible once :func:`certificate_quality` accepts it with the true apex shifts.
    """
    on = data.engaged
    if not np.any(on) or (weights is None and np.all(data.winv[on] == 1.0)):
        return None
    if data.uniform is None:
        data.uniform = _repack(data, on.astype(np.float64))
    if data.upage is None:
        data.upage = _new_page(data.uniform)
    Q = np.ascontiguousarray(wrench, dtype=np.float64)
    page, code, it, res, k = _solve_paged(
        data, data.upage, Q, _COLD, float(cone_shift), MAX_ITERATIONS, DEFAULT_TOL
    )
    if code != layout.CODE_INFEASIBLE:
        return None
    cert = page[4][k].copy()
    valid, gamma, viol, bound = _certificate_verdict(data, Q, cert, float(cone_shift))
    if not valid:
        return None
    msg = (
        f"{_MSG_INFEASIBLE} (found with uniform weights, which leave feasibility "
        f"unchanged; d.Q - support terms = {gamma:.3g}; rules out every admissible "
        f"assignment with ||F - C|| < {bound:.3g} N)"
    )
    Fz = np.zeros(data.shape)
    _, _, marg, _ = certify(grasp, Q, Fz)
    return SolveResult(
        _readonly(Fz),
        Status.INFEASIBLE,
        msg,
        "optimal",
        it,
        float(np.linalg.norm(Q)),
        _readonly(np.asarray(marg, dtype=np.float64)),
        "optimal",
        _readonly(cert),
        None,
        0,
        None,
        None,
        False,
        _readonly(np.zeros(data.m)) if data.soft else None,
    )


def solve_optimal_batch(
    grasp: Grasp,
    wrenches,
    *,
    cone_shift: float = 0.0,
    weights=None,
    warm_start=None,
    max_iterations: int = MAX_ITERATIONS,
    tol: float = DEFAULT_TOL,
):
    """:func:`solve_optimal` for k wrenches (k, 6) in one kernel call; row j equals the single call.

    Every row starts from the same ``warm_start`` (or cold).  Rows the kernel cannot
    finish are answered by :func:`solve_clarabel` (``fallbacks[j] == 1``, ``method[j]``
    "clarabel", the message says why).

    Returns
    -------
    flrs_core.result.BatchResult
        with ``requested_method`` "optimal", the rows' messages, ``certificates`` (k, 6)
        (zeros where a row has none) and ``duals`` (k, 6) (nan where the fallback
        answered).
    """
    data = kernel_inputs(grasp)
    Q = v.real_array(wrenches, "wrenches", ndim=2, limit=v.MAGNITUDE_LIMIT)
    if Q.shape[1:] != (6,):
        raise FLRSInputError("wrenches", f"expected shape (k, 6), got {Q.shape}")
    Q = np.ascontiguousarray(Q)
    c = _check_shift(cone_shift)
    if data.uses_model:
        _check_shift_below_ceilings(data, c)
    l0 = _check_warm(warm_start)
    max_iterations, tol = _check_limits(max_iterations, tol)
    k, m = Q.shape[0], data.m
    F = np.empty((k, m, 3))
    margins = np.empty((k, m))
    duals = np.empty((k, 6))
    certs = np.empty((k, 6))
    info = np.empty((k, 3))
    torques = np.zeros((k, m))
    # the single calls' model (its scratch carries their reuse record, see
    # _dual_kernel._solve_one): row j is then what the j-th of k single calls returns
    page = data.page if weights is None else _weighted(data, weights)[2]
    pages.dual_newton_batch(
        page[0], Q, l0, c, max_iterations, tol, F, margins, duals, certs, info, torques
    )
    codes = info[:, 0].astype(np.int64)
    status = _STATUS_VALUES[codes]
    methods = np.full(k, "optimal", dtype=METHOD_DTYPE)
    messages = [_MSG_CONVERGED] * k
    iterations = info[:, 1].astype(np.int64)
    residual = info[:, 2].copy()
    fallbacks = np.zeros(k, dtype=np.int64)
    verified = codes == layout.CODE_CONVERGED
    rows = _Rows(F, margins, duals, certs, torques)  # (a page's slots, for _finish_slow)
    for j in np.flatnonzero(codes != layout.CODE_CONVERGED):
        code, it, res = int(codes[j]), int(iterations[j]), float(residual[j])
        r = _finish_slow(grasp, data, Q[j], c, weights, warm_start, code, it, res, rows, j)
        torques[j] = 0.0 if r.tau is None else r.tau
        F[j], margins[j], status[j], methods[j] = (
            r.forces,
            r.friction_margin,
            r.status.value,
            r.method,
        )
        iterations[j], residual[j], messages[j], fallbacks[j] = (
            r.iterations,
            r.residual,
            r.message,
            r.fallbacks,
        )
        certs[j] = 0.0 if r.certificate is None else r.certificate
        duals[j] = np.nan if r.dual is None else r.dual
        verified[j] = r.optimal_verified
    converged = codes == layout.CODE_CONVERGED
    converged[fallbacks != 0] = status[fallbacks != 0] == Status.CONVERGED.value
    arrays = (F, status, converged, iterations, residual, margins, methods)
    for a in arrays + (fallbacks, certs, duals, verified, torques):
        a.setflags(write=False)
    return BatchResult(
        *arrays,
        tuple(messages),
        _readonly(np.full(k, np.nan)),
        fallbacks,
        "optimal",
        certs,
        duals,
        verified,
        torques if data.soft else None,
    )


# ----------------------------------------------------------------------------------
# The reference: Clarabel.
# ----------------------------------------------------------------------------------
class _ClarabelProblem:
    __slots__ = (
        "A",
        "P",
        "cones",
        "n",
        "r",
        "cone_rows",
        "cone_index",
        "engaged_index",
        "settings",
        "solver",
        "basis",
        "W",
        "Wpinv",
    )
    # Filled in by _clarabel_problem.
    A: Any  # scipy.sparse.csc_matrix (scipy ships no types)
    P: Any
    cones: list[Any]  # clarabel cone objects
    n: int
    r: int
    cone_rows: np.ndarray
    cone_index: np.ndarray
    engaged_index: np.ndarray
    settings: Any  # clarabel.DefaultSettings
    solver: Any  # clarabel.DefaultSolver, made on first use
    basis: np.ndarray
    W: np.ndarray
    Wpinv: np.ndarray


def _clarabel_settings():
    import clarabel

    s = clarabel.DefaultSettings()
    s.verbose = False
    s.max_iter = 200
    s.tol_feas = 1e-10
    s.tol_gap_abs = 1e-10
    s.tol_gap_rel = 1e-10
    s.tol_infeas_abs = 1e-10
    s.tol_infeas_rel = 1e-10
    s.presolve_enable = False
    s.chordal_decomposition_enable = False
    return s


def clarabel_problem(grasp: Grasp):
    """The cached SOCP data of ``grasp`` for Clarabel (``min 1/2 x'Px s.t. Ax + s = b, s in K``).

    Variables ``x``: stacked forces of the engaged contacts (object frame, N).  Rows:
    ``r = rank W_e`` equalities ``B^T W_e x = B^T Q`` (B an orthonormal basis of
    range(W_e), so the rows are independent), then per cone contact the second-order
    cone ``(mu (n.f - c s), t1.f, t2.f)``.  ``b = (B^T Q, -mu c s, 0, 0, ...)``.
    ``W_e`` and ``Q`` are those of the grasp's frame (:mod:`flrs_core.frame`).
    """
    import clarabel

    data = kernel_inputs(grasp)
    if data.clarabel is not None:
        return data.clarabel
    m = data.m
    kind = data.geo[:, 7]
    engaged_index = np.flatnonzero(kind != layout.CONTACT_OFF)
    cone_index = np.flatnonzero(kind == layout.CONTACT_CONE)
    n = 3 * engaged_index.size
    # the grasp matrix in the grasp's frame (the kernel's positions)
    W = grasp_matrix(data.geo[:, :3]).reshape(6, m, 3)[:, engaged_index, :].reshape(6, n)
    B = data.range_basis
    r = B.shape[1]
    rows = [B.T @ W]
    for i in cone_index:
        T = grasp.frames[i]
        mu = grasp.friction[i]
        block = np.zeros((3, n))
        col = 3 * int(np.flatnonzero(engaged_index == i)[0])
        block[0, col : col + 3] = -mu * T[:, 0]
        block[1, col : col + 3] = -T[:, 1]
        block[2, col : col + 3] = -T[:, 2]
        rows.append(block)
    A = sp.csc_matrix(np.vstack(rows))
    prob = _ClarabelProblem()
    prob.A = A
    prob.P = sp.identity(n, format="csc")
    prob.cones = ([clarabel.ZeroConeT(r)] if r else []) + [
        clarabel.SecondOrderConeT(3) for _ in cone_index
    ]
    prob.n, prob.r = n, r
    prob.cone_rows = r + 3 * np.arange(cone_index.size)
    prob.cone_index = cone_index
    prob.engaged_index = engaged_index
    prob.settings = _clarabel_settings()
    prob.solver = None
    prob.basis = B
    prob.W = W
    prob.Wpinv = np.linalg.pinv(W) if n else np.zeros((0, 6))
    data.clarabel = prob
    return prob


def _clarabel_solver(P, prob):
    """A Clarabel solver for objective ``P`` and the constraints of ``prob``, built with
    ``b = 0``: the caller sets ``b`` with ``update(b=...)`` before every solve.

    Clarabel's answer for a given ``b`` differs (by up to ~1e-8 relative) between a
    solver built with that ``b`` and one updated to it, while updates give the same
    answer whatever was solved before.  Always updating makes each solve depend on its
    own data only: a cached solver, a fresh one, ``solve`` and ``solve_batch`` agree bit
    for bit.
    """
    import clarabel

    return clarabel.DefaultSolver(
        P, np.zeros(prob.n), prob.A, np.zeros(prob.A.shape[0]), prob.cones, prob.settings
    )


def _clarabel_b(prob, grasp, Q, c):
    b = np.zeros(prob.A.shape[0])
    b[: prob.r] = prob.basis.T @ Q
    if c:
        s = grasp.engagement[prob.cone_index]
        b[prob.cone_rows] = -grasp.friction[prob.cone_index] * c * s
    return b


def _clarabel_dual(data, prob, sol, scale):
    """Clarabel's multiplier of ``W F = Q`` in the dual kernel's convention, object frame.

    Clarabel's KKT conditions ``P x + A^T z = 0`` with the equality rows ``B^T W'' x =
    B^T Q'' / sigma`` and ``P = diag(w) / alpha`` give ``w F = W''^T l'' + (cone terms)``
    with ``l'' = -alpha sigma B z_eq`` (``scale = alpha sigma``); mapped to the object
    frame by :func:`flrs_core.frame.dual_from_frame`."""
    z = np.asarray(sol.z, dtype=np.float64)
    ln = -scale * (prob.basis @ z[: prob.r]) if prob.r else np.zeros(6)
    if not np.all(np.isfinite(ln)):
        return None
    return frame_kernel.dual_from_frame(data.center, data.length, np.array(ln, dtype=np.float64))


def solve_clarabel(grasp: Grasp, wrench, *, cone_shift: float = 0.0, weights=None):
    """The reference minimum-norm solve, eqs. (2.30)-(2.32), by Clarabel (interior point).

    The SOCP of :func:`clarabel_problem`, scaled to a unit force scale (and its
    objective to entries >= 1, or <= 1 for weights spanning more than
    ``CLARABEL_WEIGHT_SPAN``), is solved with tolerances 1e-10; the answer
    is then polished (the least-norm correction ``W_e^+ (Q - W F)`` restores ``W F = Q``
    to rounding) and must pass :func:`flrs_core.result.certify` to be CONVERGED.  A
    wrench with a component outside range(W) is INFEASIBLE with that component as
    certificate; otherwise Clarabel's dual ray ``z`` gives ``d = -B z_eq``, verified by
    :func:`certificate_quality`.

    Parameters and raises as :func:`solve_optimal` (no warm start: interior point).

    A grasp with normal force bounds or soft fingers is solved as the full contact
    model by :func:`flrs_core.model.solve_model_clarabel` (bounds and torsion as linear
    rows, the objective ``sum_i w_i (||f_i||^2 + (tau_i / gamma_i)^2)``; certificates
    checked against the support function of the admissible set).

    Returns
    -------
    OptimalResult with ``method`` "clarabel" and ``dual`` None.
    """
    if isinstance(grasp, Grasp) and (grasp.has_force_bounds or grasp.has_soft_contacts):
        from .model import solve_model_clarabel

        return solve_model_clarabel(grasp, wrench, cone_shift=cone_shift, weights=weights)

    data = kernel_inputs(grasp)
    Q = _check_wrench(wrench)
    c = _check_shift(cone_shift)
    winv = _inverse_weights(data, weights)
    prob = clarabel_problem(grasp)
    zero = np.zeros((data.m, 3))
    Qn = _in_frame(data, Q)  # the grasp's frame: moments about its centre, lengths in L
    outside = _outside_range(grasp, data, prob, Q, Qn, c)
    if outside is not None:
        d, nn = outside
        msg = (
            f"{_MSG_INFEASIBLE}: the wrench has a component {nn:.3g} outside the range of "
            "the grasp matrix"
        )
        return _clarabel_result(grasp, Q, zero, Status.INFEASIBLE, msg, 0, d)
    if prob.n == 0:
        st = Status.CONVERGED if not np.any(Q) else Status.FAILED
        return _clarabel_result(grasp, Q, zero, st, "no engaged contacts", 0)

    # Homogeneity: solve for (Q, c) / sigma, a force scale of order 1, so that Clarabel's
    # absolute tolerances mean the same at every wrench size; scale the forces back.
    sigma = max(float(np.max(np.abs(Qn))), c)
    sigma = sigma if sigma > 0.0 else 1.0
    solver, alpha = _clarabel_objective(prob, winv, weights)
    solver.update(b=_clarabel_b(prob, grasp, Qn / sigma, c / sigma))
    sol = solver.solve()
    status = str(sol.status)
    it = int(sol.iterations)
    if status in ("Solved", "AlmostSolved"):
        return _clarabel_solved(grasp, data, prob, winv, c, Q, Qn, sol, sigma, alpha)
    if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
        return _clarabel_infeasible(grasp, data, prob, Q, c, sol)
    return _clarabel_result(grasp, Q, zero, Status.FAILED, f"clarabel: {status}", it)


def _clarabel_result(
    grasp, Q, F, status, msg, it, cert=None, dual=None, verified=False, torques=None
):
    """The OptimalResult of a Clarabel answer (this module's and
    :func:`flrs_core.model.solve_model_clarabel`'s): forces ``F`` (m, 3) [N] and, for the
    contact model, ``torques`` (m,) [N m], with their residual and margins for ``Q``
    (:func:`flrs_core.result.certify`)."""
    F = np.ascontiguousarray(F, dtype=np.float64).reshape(grasp.m, 3)
    _, res, marg, _ = certify(grasp, Q, F, torques)
    fields = (
        _readonly(F),
        status,
        msg,
        "clarabel",
        it,
        float(res),
        _readonly(np.asarray(marg, dtype=np.float64)),
        "clarabel",
        None if cert is None else _readonly(cert),
        None,
        0,
        None,
        None if dual is None else _readonly(dual),
        bool(verified),
    )
    if torques is None:
        return OptimalResult(*fields)
    return OptimalResult(*fields, _readonly(np.ascontiguousarray(torques, dtype=np.float64)))


def _outside_range(grasp, data, prob, Q, Qn, c):
    """``(d, size)`` when the wrench ``Qn`` (grasp's frame) has a component of relative
    size above ``NULL_TOL`` outside range(W_e) whose direction ``d`` (object frame, unit)
    :func:`certificate_quality` accepts; else None."""
    null = Qn - prob.basis @ (prob.basis.T @ Qn)
    nn = float(np.linalg.norm(null))
    if nn <= NULL_TOL * _force_scale(data, Q, c):
        return None
    d = frame_kernel.dual_from_frame(data.center, data.length, np.array(null / nn))
    d /= np.linalg.norm(d)
    ok, _, _, _ = certificate_quality(grasp, Q, d, c)
    return (d, nn) if ok else None


def _clarabel_objective(prob, winv, weights):
    """``(solver, alpha)``: a Clarabel solver of ``prob`` with the objective ``P =
    diag(w_i) / alpha`` of the engaged contacts' weights (the cached solver for unit
    weights, ``alpha = 1``).

    ``alpha = min_i w_i`` (entries >= 1) while the weights span at most
    ``CLARABEL_WEIGHT_SPAN``; beyond (engagement ratios below 1e-3, down to 1e-12: up to
    1e24) ``alpha = max_i w_i``, entries in (0, 1]: the heaviest contact sets the scale and
    the cheap ones get weights next to 0, rather than the heavy ones weights of up to
    1e24, which stall the interior point (its KKT system and the multiplier of W F = Q
    grow with the largest entry of P)."""
    eng = prob.engaged_index
    if weights is None and np.all(winv[eng] == 1.0):
        if prob.solver is None:
            prob.solver = _clarabel_solver(prob.P, prob)
        return prob.solver, 1.0
    pw = 1.0 / winv[eng]
    span = float(np.max(pw) / np.min(pw))
    alpha = float(np.min(pw) if span <= CLARABEL_WEIGHT_SPAN else np.max(pw))
    pw = pw / alpha
    return _clarabel_solver(sp.diags(np.repeat(pw, 3), format="csc"), prob), alpha


def _clarabel_solved(grasp, data, prob, winv, c, Q, Qn, sol, sigma, alpha):
    """Clarabel's forces scaled back by ``sigma``, polished (the least-norm correction
    ``W_e^+ (Q - W F)``, else raw when the polish pushes a contact on its cone boundary
    out by rounding), certified, and shown optimal or not by its multiplier."""
    status, it = str(sol.status), int(sol.iterations)
    eng = prob.engaged_index
    x = sigma * np.asarray(sol.x)
    F = np.zeros((data.m, 3))
    Fe = x.reshape(-1, 3)
    corr = prob.Wpinv @ (Qn - prob.W @ x)  # least-norm polish of W F = Q
    dual = _clarabel_dual(data, prob, sol, alpha * sigma)
    F[eng] = Fe + corr.reshape(-1, 3)
    valid, _, _, reason = certify(grasp, Q, F)
    if not valid:
        F[eng] = Fe
        valid, _, _, _ = certify(grasp, Q, F)
    if not valid:
        msg = f"clarabel: {status}, but the forces fail certification ({reason})"
        return _clarabel_result(grasp, Q, F, Status.NOT_CONVERGED, msg, it, None, dual)
    verified, gap = _optimality(data, winv, c, Q, F, dual)
    msg = (
        f"clarabel: {status}; certified; optimal to {max(gap, 0.0):.1g} of the objective "
        "(duality gap of its multiplier)"
        if verified
        else f"clarabel: {status}; certified, but NOT shown optimal: the duality gap of its "
        f"multiplier is {gap:.3g} of the objective (above {OPTIMALITY_RTOL:g})"
    )
    return _clarabel_result(grasp, Q, F, Status.CONVERGED, msg, it, None, dual, verified)


def _clarabel_infeasible(grasp, data, prob, Q, c, sol):
    """INFEASIBLE with Clarabel's dual ray ``d = -B z_eq`` (object frame, unit) when
    :func:`certificate_quality` accepts it, else FAILED."""
    status, it = str(sol.status), int(sol.iterations)
    zero = np.zeros((data.m, 3))
    z = np.asarray(sol.z)
    d = frame_kernel.dual_from_frame(
        data.center, data.length, np.array(-(prob.basis @ z[: prob.r]), dtype=np.float64)
    )
    dn = float(np.linalg.norm(d))
    if dn > 0.0:
        d = d / dn
        ok, gamma, viol, bound = certificate_quality(grasp, Q, d, c)
        if ok:
            msg = (
                f"{_MSG_INFEASIBLE} (clarabel: {status}; rules out every admissible "
                f"assignment with ||F - C|| < {bound:.3g} N)"
            )
            return _clarabel_result(grasp, Q, zero, Status.INFEASIBLE, msg, it, d)
    msg = f"clarabel: {status}, but its certificate does not verify"
    return _clarabel_result(grasp, Q, zero, Status.FAILED, msg, it)

"""The result of a solve, and the one validity test every solver's answer passes.

No solver in flrs_core reports ``Status.CONVERGED`` unless :func:`certify` accepted its
forces: ``W F = Q`` to a relative tolerance and every engaged, uni-directional contact
inside its Coulomb cone.  That is the project's promise to a robot: a result marked
converged never makes the object slip.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from typing import Any, NamedTuple, Self

import numpy as np

from . import _dual_kernel as _kern
from . import _validation as v
from .constants import CONE_ATOL, WRENCH_RTOL
from .errors import FLRSInputError
from .grasp import Grasp

__all__ = [
    "Status",
    "SolveResult",
    "BatchResult",
    "friction_margin",
    "wrench_residual",
    "certify",
    "residual_rounding_bound",
    "frame_residual",
    "WRENCH_RTOL",
    "CONE_ATOL",
]

# WRENCH_RTOL (on ``||W F - Q||``) and CONE_ATOL (on the friction margin), both relative
# to ``max(||F||, ||Q''||, tiny)``: flrs_core.constants, re-exported here.


class Status(str, enum.Enum):
    """What a solve achieved.  Only ``CONVERGED`` means the forces may be applied."""

    CONVERGED = "converged"
    """Forces satisfy W F = Q and every friction cone (checked by :func:`certify`)."""
    NOT_CONVERGED = "not_converged"
    """The solver stopped (iteration cap, stall) without valid forces; ``forces`` is its
    last iterate, which satisfies W F = Q but violates some cone."""
    INFEASIBLE = "infeasible"
    """No admissible forces exist for this grasp and wrench; ``certificate`` proves it."""
    FAILED = "failed"
    """Numerical failure of the solver (the message says which)."""

    def __str__(self) -> str:  # "converged", not "Status.CONVERGED"
        return self.value


def _norms(X: np.ndarray) -> np.ndarray:
    """Euclidean norms of the rows of X (k, n), without underflow or overflow.

    ``np.linalg.norm`` squares first: a 1e-200 N tangential force squares to 0 and the
    cone test would pass it.  Rows are rescaled by their largest magnitude instead.
    """
    a = np.max(np.abs(X), axis=1) if X.shape[1] else np.zeros(X.shape[0])
    ok = (a > 0.0) & np.isfinite(a)
    safe = np.where(ok, a, 1.0)
    return np.where(ok, a * np.sqrt(np.sum((X / safe[:, None]) ** 2, axis=1)), a)


def _norm(x: np.ndarray) -> float:
    return float(_norms(np.reshape(x, (1, -1)))[0])


def _grasp(grasp) -> Grasp:
    if not isinstance(grasp, Grasp):
        raise FLRSInputError("grasp", f"expected a flrs_core.Grasp, got {type(grasp).__name__}")
    return grasp


def _forces(grasp, forces, finite=True) -> np.ndarray:
    """(m, 3) or (3m,) real forces as an (m, 3) float64 array, or FLRSInputError."""
    F = v.real_array(forces, "forces", finite=finite)
    if F.shape not in ((grasp.m, 3), (3 * grasp.m,)):
        raise FLRSInputError(
            "forces",
            f"expected shape ({grasp.m}, 3) or ({3 * grasp.m},) for "
            f"{grasp.m} contacts, got {F.shape}",
        )
    return F.reshape(grasp.m, 3)


def friction_margin(grasp, forces) -> np.ndarray:
    """Per-contact friction margin ``mu_i (n_i . f_i) - ||f_i - (n_i . f_i) n_i||`` [N].

    Non-negative inside the Coulomb cone of eq. (2.32) (``e_N . f >= beta ||f||`` with
    ``beta = 1/sqrt(1 + mu^2)`` is the same set).  ``+inf`` for bi-directional contacts
    (appendix A.3), which carry no friction constraint.

    Parameters
    ----------
    grasp : Grasp
    forces : (m, 3) (or (3m,)) contact forces [N], object frame.

    Returns
    -------
    (m,) array [N].

    Raises
    ------
    FLRSInputError for a non-Grasp, or forces of the wrong shape, dtype or not finite.
    """
    forces = _forces(_grasp(grasp), forces)
    return _friction_margin(grasp, forces)


def _friction_margin(grasp, forces: np.ndarray) -> np.ndarray:
    fn = np.einsum("ij,ij->i", forces, grasp.normals)
    ft = forces - fn[:, None] * grasp.normals
    margin = grasp.friction * fn - _norms(ft)
    return np.where(grasp.bidirectional, np.inf, margin)


def wrench_residual(grasp, forces, wrench) -> float:
    """``||W F - Q||`` over force [N] and moment [N m] components, eq. (2.10).

    ``forces`` (m, 3) or (3m,) [N], ``wrench`` (6,); FLRSInputError when malformed.
    """
    forces = _forces(_grasp(grasp), forces)
    wrench = v.real_array(wrench, "wrench", shape=(6,))
    return _wrench_residual(grasp, forces, wrench)


def _wrench_residual(grasp, forces: np.ndarray, wrench: np.ndarray) -> float:
    return _norm(grasp.grasp_matrix @ forces.reshape(-1) - wrench)


def frame_residual(grasp, forces, wrench):
    """``(r, bound, Q'')``: the wrench residual in the grasp's frame, ``r = ||W'' F - Q''||``
    [N] (force, and moment about the engaged contacts' centroid in units of the grasp's
    size: :mod:`flrs_core.frame`), the bound of :func:`residual_rounding_bound` and the
    wrench there (6,).  ``forces`` (m, 3) float64, ``wrench`` (6,) float64, checked."""
    fr = grasp.frame
    Qn, qbound = _kern.to_frame(fr.center, fr.length, np.array(wrench, dtype=np.float64))
    F = np.asarray(forces, dtype=np.float64).reshape(grasp.m, 3)
    P = fr.positions
    with np.errstate(over="ignore", invalid="ignore"):
        r = np.concatenate([F.sum(axis=0), _cross_sum(P, F)]) - Qn
        total = float(np.sum(np.abs(Qn))) + float(
            np.sum(np.sum(np.abs(F), axis=1) * (1.0 + 2.0 * np.max(np.abs(P), axis=1)))
        )
        bound = (2 * grasp.m + 4) * float(np.finfo(np.float64).eps) * total + float(qbound)
    return _norm(r), bound, Qn


def _cross_sum(P, F):
    """``sum_i p_i x f_i`` (3,) for (m, 3) arrays."""
    return np.array(
        [
            np.sum(P[:, 1] * F[:, 2] - P[:, 2] * F[:, 1]),
            np.sum(P[:, 2] * F[:, 0] - P[:, 0] * F[:, 2]),
            np.sum(P[:, 0] * F[:, 1] - P[:, 1] * F[:, 0]),
        ]
    )


def residual_rounding_bound(grasp, forces: np.ndarray, wrench: np.ndarray) -> float:
    """Bound on the rounding error of the residual :func:`certify` computes [N].

    In the grasp's frame (positions ``q_i``, wrench ``Q''``, see :mod:`flrs_core.frame`):
    ``(2m + 4) eps (||Q''||_1 + sum_i ||f_i||_1 (1 + 2 ||q_i||_inf))`` - each component of
    ``W'' F - Q''`` sums at most 2m + 1 products and differences, each exact to ``eps``
    relative, and ``|q_i| <= 1`` or so - plus the rounding of ``Q''`` itself (its
    moment about the centroid is computed with error-free products: about
    ``eps ||Q''_m||_1``).  About 1e-15 ||F|| wherever the origin is and whatever the
    grasp's size: measured in the object frame, moments of contacts 1e20 m from the
    origin cancel and a residual computed as 0 may truly be 1e3 N m.
    """
    F = np.asarray(forces, dtype=np.float64).reshape(grasp.m, 3)
    Q = np.asarray(wrench, dtype=np.float64).reshape(6)
    return frame_residual(grasp, F, Q)[1]


def certify(grasp, wrench: np.ndarray, forces: np.ndarray):
    """Check forces against the wrench and the cones.

    Everything is measured in the grasp's own frame (:mod:`flrs_core.frame`): the
    wrench ``Q'' = (Q_f, (Q_m - c x Q_f) / L)`` and the grasp matrix ``W''`` of the
    positions ``(p_i - c) / L`` (c the engaged contacts' centroid, L the grasp's size),
    so that the verdict does not depend on where the origin is or on the unit of length.
    With ``scale = max(||F||, ||Q''||, tiny)`` (``||.||`` the Euclidean norm over all
    components, all in N), the forces are valid iff

    * ``||W'' F - Q''|| + bound <= WRENCH_RTOL * scale`` - that is, ``W F = Q`` to 1e-9
      relative to ``max(||F||, ||Q''||)``, not to ``||Q''||`` alone; ``bound`` is the
      rounding bound of :func:`residual_rounding_bound` (about 1e-15 of the scale);
    * every uni-directional engaged contact has margin
      ``mu_i (n_i . f_i) - ||f_i,t|| >= -CONE_ATOL * scale`` (bi-directional ones have
      ``+inf``);
    * every contact with engagement 0 carries ``||f_i|| <= CONE_ATOL * scale``;
    * ``scale``, the residual and the margins are finite and not NaN.  Forces whose norm
      overflows (above about 1.8e308 N) are refused: they cannot be measured, and with an
      infinite scale every test above would pass.

    Returns ``(valid, residual, margins, reason)`` where ``reason`` is ``""`` when valid
    and ``residual`` is ``||W'' F - Q''||`` [N] (:func:`wrench_residual` gives the object
    frame's ``||W F - Q||``).
    Forces (m, 3) or (3m,) that are not finite are reported as invalid (a solver's bad
    answer); a malformed grasp, wrench (shape, dtype, not finite) or forces array raises
    FLRSInputError.
    """
    forces = _forces(_grasp(grasp), forces, finite=False)
    wrench = v.real_array(wrench, "wrench", shape=(6,))
    if not np.all(np.isfinite(forces)):
        return False, float("inf"), np.full(grasp.m, -np.inf), "forces are not finite"
    with np.errstate(over="ignore", invalid="ignore"):
        residual, bound, Qn = frame_residual(grasp, forces, wrench)
        margins = _friction_margin(grasp, forces)
        fnorm = _norm(forces)
        qnorm = _norm(Qn)
    scale = max(fnorm, qnorm, np.finfo(float).tiny)
    if not np.isfinite(scale):
        return (
            False,
            residual,
            margins,
            "the force norm overflows; forces this large cannot be certified",
        )
    if not residual <= WRENCH_RTOL * scale:  # NaN and inf fail
        return (
            False,
            residual,
            margins,
            f"wrench residual {residual:.3g} exceeds {WRENCH_RTOL:g} relative",
        )
    if not residual + bound <= WRENCH_RTOL * scale:
        return (
            False,
            residual,
            margins,
            (
                f"wrench residual {residual:.3g} cannot be certified: its "
                f"rounding bound is {bound:.3g}"
            ),
        )
    bad = np.flatnonzero(~(margins >= -CONE_ATOL * scale))  # NaN fails
    if bad.size:
        i = int(bad[0])
        return (
            False,
            residual,
            margins,
            f"contact {i} outside its friction cone by {-margins[i]:.3g} N",
        )
    off = np.flatnonzero((grasp.engagement == 0.0) & ~(_norms(forces) <= CONE_ATOL * scale))
    if off.size:
        return False, residual, margins, f"disengaged contact {int(off[0])} carries force"
    return True, residual, margins, ""


class SolveResult(NamedTuple):
    """Outcome of :func:`flrs_core.solve`, in the spirit of ``scipy.optimize.OptimizeResult``.

    Immutable (a named tuple, so that building one costs well under a microsecond in the
    1 kHz loop); its arrays are read-only and no later solve writes to them (the exact
    kernel's are views of a result slot of their own, see :mod:`flrs_core.exact`: a kept
    result keeps that slot's page, up to 64 KB, alive - copy the arrays of results that
    are stored for long).

    Attributes
    ----------
    forces : (m, 3) contact forces [N], object frame (read-only).
    status : Status
    message : str, why it ended.
    method : str, the solver that produced ``forces`` ("flrs", "optimal", "clarabel").
    iterations : int, FLRS internal-force updates (the seed counts one more, its
        pseudoinverse start) or the exact solver's iterations.
    residual : float [N], ``||W F - Q||`` measured in the grasp's frame (force, and
        moment about the engaged contacts' centroid divided by the grasp's size:
        :func:`certify`, :mod:`flrs_core.frame`).  A ``CONVERGED`` result has
        ``residual <= 1e-9 max(||F||, ||Q''||)`` - relative to the larger of the force
        and wrench norms, not to ||Q''|| alone.
    friction_margin : (m,) [N], see :func:`friction_margin`.
    requested_method : str, what the caller asked for (e.g. "auto").
    certificate : (6,) or None; for ``INFEASIBLE``, a direction d with d.Q > 0 and
        W_i^T d in the polar of every engaged contact's cone (no admissible F can
        produce Q).  FLRS claims infeasibility only for a wrench outside the range of
        the engaged contacts' grasp matrix; its d then has ``W_i^T d = 0`` for every
        engaged contact (:func:`flrs_core.flrs.range_certificate`).
    c_max : float or None, the seed's convergence bound C_max (eq. 5.52), FLRS only.
    fallbacks : int, how many times a further solver had to be called.
    history : dict of arrays or None (``forces``: (k+1, m, 3), ``errors``: (k+1, m, 3),
        ``controlling``: (k,)), when asked for with ``history=True``.
    dual : (6,) or None, the Lagrange multiplier ``l`` of ``W F = Q`` (object frame) of
        an exact answer: the dual kernel's, or Clarabel's equality multiplier mapped to
        the same convention; pass it, or the result, as ``warm_start`` of the next exact
        solve.  None for FLRS.
    optimal_verified : bool, True when the forces are shown to be the (weighted)
        minimum-norm optimum by ``dual``: the weak-duality gap of
        :func:`flrs_core.exact.optimality_gap` is below ``OPTIMALITY_RTOL``, so the norm
        is within 5e-9 of the minimum.  A CONVERGED exact answer with False is valid
        (it passed :func:`certify`) but not shown optimal; the message says so.  Always
        False for FLRS (a heuristic) and for answers that are not CONVERGED.
    """

    forces: np.ndarray
    status: Status
    message: str
    method: str
    iterations: int
    residual: float
    friction_margin: np.ndarray
    requested_method: str = ""
    certificate: np.ndarray | None = None
    c_max: float | None = None
    fallbacks: int = 0
    history: dict | None = None
    dual: np.ndarray | None = None
    optimal_verified: bool = False

    @property
    def converged(self) -> bool:
        """True iff the forces are valid (status CONVERGED)."""
        return self.status is Status.CONVERGED

    @property
    def success(self) -> bool:
        """Alias of :attr:`converged`."""
        return self.status is Status.CONVERGED

    @property
    def force_norm(self) -> float:
        """||F|| over all contacts [N]."""
        return float(np.linalg.norm(self.forces))

    def __repr__(self) -> str:
        return (
            f"SolveResult(status={self.status.value}, method={self.method!r}, "
            f"iterations={self.iterations}, residual={self.residual:.3g}, "
            f"force_norm={self.force_norm:.6g}, message={self.message!r})"
        )


#: dtypes of the per-row string columns of :class:`BatchResult`.
STATUS_DTYPE = np.dtype("<U13")
METHOD_DTYPE = np.dtype("<U16")


class _BatchFields(NamedTuple):
    """The fields of :class:`BatchResult` (see there)."""

    forces: np.ndarray
    status: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    friction_margin: np.ndarray
    method: np.ndarray
    messages: tuple
    c_max: np.ndarray
    fallbacks: np.ndarray
    requested_method: str
    certificates: np.ndarray | None = None
    duals: np.ndarray | None = None
    optimal_verified: np.ndarray | None = None


class BatchResult(_BatchFields):
    """Results for k wrenches, one row per wrench (immutable; arrays read-only).

    The one batch type of flrs_core: :func:`flrs_core.solve_batch` returns it for every
    method, and so does :func:`flrs_core.exact.solve_optimal_batch`.  Row b holds what
    the single solve of ``wrenches[b]`` returns.

    Attributes
    ----------
    forces : (k, m, 3) [N], object frame.
    status : (k,) str, ``Status`` values ("converged", "not_converged", ...).
    converged : (k,) bool.
    iterations : (k,) int.
    residual : (k,) ||W F - Q||.
    friction_margin : (k, m) [N].
    method : (k,) str, the solver that answered each row.
    messages : tuple of k str, each row's ``SolveResult.message``.
    c_max : (k,) float, FLRS's last C_max (nan where none).
    fallbacks : (k,) int, 1 where a further solver answered the row.
    requested_method : str.
    certificates : (k, 6) or None; row b is the row's ``certificate`` (zeros where it
        has none).
    duals : (k, 6) or None; row b is the row's ``dual`` (usable as a ``warm_start``),
        nan where the row has none (FLRS).
    optimal_verified : (k,) bool or None; row b is the row's ``optimal_verified``.

    ``len(batch)`` is k, the number of wrenches (not the number of fields, as for a
    plain named tuple); ``batch._replace(...)`` works as for any named tuple.
    """

    __slots__ = ()

    def __len__(self) -> int:
        return self.forces.shape[0]

    # typeshed types NamedTuple._make generically over the class (_NT); a subclass's
    # override cannot restate that signature, so mypy's override check is silenced here.
    @classmethod
    def _make(cls, iterable: Iterable[Any]) -> Self:  # type: ignore[override]
        # The named tuple's own _make (which _replace calls) checks the field count with
        # len(), which here is the number of wrenches; count the tuple's items instead.
        # (typing.NamedTuple forbids overriding _make in the class that declares the
        # fields, hence the _BatchFields base.)
        result = tuple.__new__(cls, iterable)
        if tuple.__len__(result) != len(cls._fields):
            raise TypeError(f"Expected {len(cls._fields)} arguments, got {tuple.__len__(result)}")
        return result

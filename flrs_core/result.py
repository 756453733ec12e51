"""The result of a solve, and the one validity test every solver's answer passes.

No solver in flrs_core reports ``Status.CONVERGED`` unless :func:`certify` accepted its
forces: ``W F = Q`` to a relative tolerance and every engaged, uni-directional contact
inside its Coulomb cone.  That is the project's promise to a robot: a result marked
converged never makes the object slip.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from typing import Any, NamedTuple, Self

import numpy as np

from . import _frame_kernel as _kern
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


def _torques(grasp, torques, finite=True) -> np.ndarray | None:
    """(m,) real torques [N m] as float64, None for None, or FLRSInputError."""
    if torques is None:
        return None
    return v.real_array(torques, "torques", shape=(grasp.m,), finite=finite)


def friction_margin(grasp, forces, torques=None) -> np.ndarray:
    """Per-contact margin [N]: the smallest slack of the constraints contact i has.

    * Coulomb cone, eq. (2.32): ``mu_i f_n,i - ||f_i - f_n,i n_i||`` with
      ``f_n,i = n_i . f_i`` (``e_N . f >= beta ||f||``, ``beta = 1/sqrt(1 + mu^2)``, is the
      same set) - the only one of today's point contacts;
    * soft finger (``torsional_friction`` gamma_i > 0): ``f_n,i - |tau_i| / gamma_i``,
      the normal force to spare for the moment tau_i [N m]; a point contact (gamma_i = 0)
      with ``tau_i != 0`` has margin ``-inf``;
    * normal force bounds (where set): ``f_n,i - min_normal_force_i`` and
      ``max_normal_force_i - f_n,i``.

    Every slack is a force [N], so the margin is non-negative exactly when the contact's
    force is admissible and tells by how much it is; contacts without bounds or
    torsion get today's cone margin unchanged.  Bi-directional contacts (appendix A.3)
    have no cone: ``+inf``, or ``max_normal_force_i - ||f_i||`` under a ceiling.  Bounds
    and torsion are not applied to disengaged contacts (engagement 0; :func:`certify`
    requires that they carry nothing).

    Parameters
    ----------
    grasp : Grasp
    forces : (m, 3) (or (3m,)) contact forces [N], object frame.
    torques : (m,) moments about the normals [N m], optional (default zeros).

    Returns
    -------
    (m,) array [N].

    Raises
    ------
    FLRSInputError for a non-Grasp, or forces or torques of the wrong shape, dtype or not
    finite.
    """
    forces = _forces(_grasp(grasp), forces)
    return _friction_margin(grasp, forces, _torques(grasp, torques))


def _margin_terms(grasp, forces: np.ndarray, torques) -> dict:
    """The slacks of :func:`friction_margin` by constraint, (m,) [N] each (``+inf`` where
    a contact does not have that constraint)."""
    fn = np.einsum("ij,ij->i", forces, grasp.normals)
    ft = forces - fn[:, None] * grasp.normals
    uni = ~grasp.bidirectional
    terms = {"friction cone": np.where(uni, grasp.friction * fn - _norms(ft), np.inf)}
    if not (grasp.has_force_bounds or grasp.has_soft_contacts or torques is not None):
        return terms
    on = grasp.engagement != 0.0
    gamma = grasp.torsional_friction
    tau = np.zeros(grasp.m) if torques is None else torques
    with np.errstate(divide="ignore", invalid="ignore"):
        torsion = np.where(gamma > 0.0, fn - np.abs(tau) / np.where(gamma > 0.0, gamma, 1.0), 0)
    torsion = np.where(gamma > 0.0, torsion, np.where(tau == 0.0, np.inf, -np.inf))
    terms["torsion limit"] = np.where(on | (tau != 0.0), torsion, np.inf)
    lo, hi = grasp.min_normal_force, grasp.max_normal_force
    terms["min_normal_force"] = np.where(on & uni & (lo > 0.0), fn - lo, np.inf)
    with np.errstate(invalid="ignore"):
        top = np.where(uni, hi - fn, hi - _norms(forces))
    terms["max_normal_force"] = np.where(on & (hi < np.inf), top, np.inf)
    return terms


def _friction_margin(grasp, forces: np.ndarray, torques=None) -> np.ndarray:
    terms = _margin_terms(grasp, forces, torques)
    if len(terms) == 1:
        return terms["friction cone"]
    return np.minimum.reduce(list(terms.values()))


def wrench_residual(grasp, forces, wrench, torques=None) -> float:
    """``||W F + sum_i tau_i n_i - Q||`` over force [N] and moment [N m] components,
    eq. (2.10) (the soft-finger moments ``tau_i n_i`` [N m] only with ``torques``).

    ``forces`` (m, 3) or (3m,) [N], ``wrench`` (6,), ``torques`` (m,) or None;
    FLRSInputError when malformed.
    """
    forces = _forces(_grasp(grasp), forces)
    wrench = v.real_array(wrench, "wrench", shape=(6,))
    return _wrench_residual(grasp, forces, wrench, _torques(grasp, torques))


def _wrench_residual(grasp, forces: np.ndarray, wrench: np.ndarray, torques=None) -> float:
    r = grasp.grasp_matrix @ forces.reshape(-1) - wrench
    if torques is not None:
        r[3:] += torques @ grasp.normals
    return _norm(r)


def frame_residual(grasp, forces, wrench, torques=None):
    """``(r, bound, Q'')``: the wrench residual in the grasp's frame,
    ``r = ||W'' F + sum_i (tau_i / L) n_i - Q''||`` [N] (force, and moment about the
    engaged contacts' centroid in units of the grasp's size L: :mod:`flrs_core.frame`),
    the bound of :func:`residual_rounding_bound` and the wrench there (6,).  ``forces``
    (m, 3) float64, ``wrench`` (6,) float64, ``torques`` (m,) [N m] or None, checked."""
    fr = grasp.frame
    Qn, qbound = _kern.to_frame(fr.center, fr.length, np.array(wrench, dtype=np.float64))
    F = np.asarray(forces, dtype=np.float64).reshape(grasp.m, 3)
    P = fr.positions
    with np.errstate(over="ignore", invalid="ignore"):
        r = np.concatenate([F.sum(axis=0), _cross_sum(P, F)]) - Qn
        total = float(np.sum(np.abs(Qn))) + float(
            np.sum(np.sum(np.abs(F), axis=1) * (1.0 + 2.0 * np.max(np.abs(P), axis=1)))
        )
        if torques is not None:
            tn = np.asarray(torques, dtype=np.float64) / fr.length  # (L a power of two)
            r[3:] += tn @ grasp.normals
            total += 2.0 * float(np.sum(np.abs(tn)))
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


def certify(grasp, wrench: np.ndarray, forces: np.ndarray, torques=None):
    """Check forces (and soft-finger torques) against the wrench, the cones and bounds.

    Everything is measured in the grasp's own frame (:mod:`flrs_core.frame`): the
    wrench ``Q'' = (Q_f, (Q_m - c x Q_f) / L)`` and the grasp matrix ``W''`` of the
    positions ``(p_i - c) / L`` (c the engaged contacts' centroid, L the grasp's size),
    so that the verdict does not depend on where the origin is or on the unit of length.
    With ``scale = max(||F||, ||Q''||, tiny)`` (``||.||`` the Euclidean norm over all
    components, all in N), the forces are valid iff

    * ``||W'' F - Q''|| + bound <= WRENCH_RTOL * scale`` - that is, ``W F = Q`` to 1e-9
      relative to ``max(||F||, ||Q''||)``, not to ``||Q''||`` alone; ``bound`` is the
      rounding bound of :func:`residual_rounding_bound` (about 1e-15 of the scale);
    * every engaged contact has :func:`friction_margin` ``>= -CONE_ATOL * scale``: its
      cone ``mu_i (n_i . f_i) - ||f_i,t||`` (bi-directional ones: ``+inf``), and where
      the grasp has them its normal force bounds and torsion limit ``|tau_i| <= gamma_i
      f_n,i``, each slack in N (a point contact with a torque fails);
    * every contact with engagement 0 carries ``||f_i|| <= CONE_ATOL * scale``;
    * ``scale``, the residual and the margins are finite and not NaN.  Forces whose norm
      overflows (above about 1.8e308 N) are refused: they cannot be measured, and with an
      infinite scale every test above would pass.

    With soft fingers ``torques`` (m,) [N m] are part of the answer: the moment of
    ``W F`` gains ``sum_i tau_i n_i`` and ``||F||`` in the scale becomes
    ``||(F, tau / L)||``; None means zeros.

    Returns ``(valid, residual, margins, reason)`` where ``reason`` is ``""`` when valid
    and ``residual`` is ``||W'' F - Q''||`` [N] (:func:`wrench_residual` gives the object
    frame's ``||W F - Q||``).
    Forces (m, 3) or (3m,) (and torques) that are not finite are reported as invalid (a
    solver's bad answer); a malformed grasp, wrench (shape, dtype, not finite), forces
    or torques array raises FLRSInputError.
    """
    forces = _forces(_grasp(grasp), forces, finite=False)
    wrench = v.real_array(wrench, "wrench", shape=(6,))
    torques = _torques(grasp, torques, finite=False)
    if not np.all(np.isfinite(forces)) or (
        torques is not None and not np.all(np.isfinite(torques))
    ):
        return False, float("inf"), np.full(grasp.m, -np.inf), "forces are not finite"
    with np.errstate(over="ignore", invalid="ignore"):
        residual, bound, Qn = frame_residual(grasp, forces, wrench, torques)
        terms = _margin_terms(grasp, forces, torques)
        margins = (
            terms["friction cone"] if len(terms) == 1 else np.minimum.reduce(list(terms.values()))
        )
        fnorm = _norm(forces)
        if torques is not None:
            fnorm = math.hypot(fnorm, _norm(torques / grasp.frame.length))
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
    for what, slack in terms.items():
        bad = np.flatnonzero(~(slack >= -CONE_ATOL * scale))  # NaN fails
        if bad.size:
            i = int(bad[0])
            where = "outside its friction cone" if what == "friction cone" else f"beyond its {what}"
            return False, residual, margins, f"contact {i} {where} by {-slack[i]:.3g} N"
    carried = _norms(forces)
    if torques is not None:
        carried = np.hypot(carried, torques / grasp.frame.length)
    off = np.flatnonzero((grasp.engagement == 0.0) & ~(carried <= CONE_ATOL * scale))
    if off.size:
        return False, residual, margins, f"disengaged contact {int(off[0])} carries force"
    return True, residual, margins, ""


class _SolveFields(NamedTuple):
    """The fields of :class:`SolveResult` (see there)."""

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
    tau: np.ndarray | None = None
    capacity: float = math.nan


class SolveResult(_SolveFields):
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
    torques : (m,) [N m] (read-only), the soft-finger moments tau_i about the contact
        normals (the object's moment includes ``sum_i tau_i n_i``); zeros for point
        contacts and for every solver's answer on a grasp without soft contacts.
    tau : (m,) or None, the stored torques (None: all zero); read :attr:`torques`.
    capacity : float, :func:`flrs_core.wrench_capacity` of the grasp and this wrench,
        when the solve was asked for it (``capacity=True``); NaN otherwise.

    (A subclass of a named tuple of these fields.  The exact kernel's fast path builds
    its results with ``tuple.__new__`` from the first 14 fields; the trailing fields of
    such a result read as their defaults, ``tau`` None and ``capacity`` NaN, and
    ``_replace`` pads them: :data:`_TAIL`.)
    """

    __slots__ = ()

    tau = property(
        lambda self: tuple.__getitem__(self, 14) if tuple.__len__(self) > 14 else None,
        doc="(m,) stored torques [N m] or None (all zero); read :attr:`torques`",
    )
    capacity = property(
        lambda self: tuple.__getitem__(self, 15) if tuple.__len__(self) > 15 else math.nan,
        doc="wrench capacity when asked for (``capacity=True``), else NaN",
    )

    @classmethod
    def _make(cls, iterable: Iterable[Any]) -> Self:  # type: ignore[override]
        items = tuple(iterable)
        n = len(cls._fields)
        if _N_LEADING <= len(items) < n:
            items += _TAIL[len(items) - _N_LEADING :]
        if len(items) != n:
            raise TypeError(f"Expected {n} arguments, got {len(items)}")
        return tuple.__new__(cls, items)

    def _full(self) -> Self:
        """This result with every field: one built from the leading fields (the exact
        kernel's fast path) padded with the trailing defaults."""
        if tuple.__len__(self) == len(self._fields):
            return self
        return self._make(tuple.__iter__(self))

    def _replace(self, /, **changes) -> Self:
        return _SolveFields._replace(self._full(), **changes)

    def _asdict(self) -> dict[str, Any]:
        """Every field by name, as for any result (the trailing defaults included)."""
        return dict(zip(self._fields, tuple.__iter__(self._full()), strict=True))

    @property
    def torques(self) -> np.ndarray:
        """(m,) moments about the contact normals [N m] (zeros for point contacts)."""
        if self.tau is not None:
            return self.tau
        z = np.zeros(self.forces.shape[0])
        z.setflags(write=False)
        return z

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


#: Results built positionally from the first _N_LEADING fields (the exact kernel's fast
#: path, ``tuple.__new__``) get the trailing fields' defaults _TAIL (tau, capacity).
_N_LEADING = 14
_TAIL = (None, math.nan)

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
    taus: np.ndarray | None = None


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
    torques : (k, m) [N m], row b the row's ``torques`` (zeros without soft contacts);
        ``taus`` holds them as stored (None: all zero).

    ``len(batch)`` is k, the number of wrenches (not the number of fields, as for a
    plain named tuple); ``batch._replace(...)`` works as for any named tuple.
    """

    __slots__ = ()

    def __len__(self) -> int:
        return self.forces.shape[0]

    @property
    def torques(self) -> np.ndarray:
        """(k, m) moments about the contact normals [N m] (zeros for point contacts)."""
        if self.taus is not None:
            return self.taus
        z = np.zeros(self.forces.shape[:2])
        z.setflags(write=False)
        return z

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

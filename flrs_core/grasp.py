"""Grasp geometry: contact frames, the grasp matrix and its pseudoinverse.

Everything here is computed once per grasp (seed section 2.2, appendix B ``cf_ini.m``
and ``gf_ini.m``) and then shared by every solve.

Conventions
-----------
* Object frame: contact positions ``p_i`` [m] and inward unit normals ``n_i``.
* Contact force ``f_i`` [N] in the object frame; ``F`` stacks them (3m,), eq. (2.11).
* Wrench ``Q = (force [N], moment [N m])`` at the object-frame origin, eq. (2.10).
* Contact frame ``T_i`` (3x3): columns ``(n_i, t1_i, t2_i)``, so that
  ``f_object = T_i @ f_local`` and ``f_local = T_i.T @ f_object``.  The frames are built
  as the seed's ``cf_ini.m`` builds them (appendix B; see :func:`contact_frame`), but
  ``f_sol.m`` converts to the local frame with ``T_i * F`` - no transpose, right only
  because ``T_i`` happens to be symmetric for its contacts 1-3.  We use the transpose
  (the C code ``cfa.c`` does too); see ``docs/design.md``, "Contact frames: local =
  T_i^T f".
"""

from __future__ import annotations

import functools
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike

from . import _grasp_kernel as _tables
from . import _validation as v
from ._grasp_kernel import BUF_LEN, BUF_MU, BUF_N, BUF_S
from .constants import COINCIDENT_TOLERANCE
from .errors import FLRSInputError
from .frame import GraspFrame, make_frame

__all__ = [
    "Grasp",
    "cross_product_matrix",
    "grasp_matrix",
    "contact_frame",
    "internal_force_directions",
    "sphere_positions",
    "sphere_grasp",
    "SEED_GRASPS",
    "SEED_SPHERE_ANGLES",
]


def _cross_product_matrix(p: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]], dtype=np.float64)


def cross_product_matrix(p) -> np.ndarray:
    """Skew matrix ``P`` with ``P @ f == np.cross(p, f)``, eq. (2.14).

    Parameters
    ----------
    p : (3,) array, position [m].

    Returns
    -------
    (3, 3) array [m].

    >>> cross_product_matrix(np.array([1.0, 0, 0])) @ np.array([0, 1.0, 0])
    array([0., 0., 1.])
    """
    return _cross_product_matrix(v.real_array(p, "p", shape=(3,)))


def _grasp_matrix(positions: np.ndarray) -> np.ndarray:
    m = positions.shape[0]
    W = np.zeros((6, m, 3))  # W[:, i, :] is the (6, 3) block of contact i
    W[0, :, 0] = W[1, :, 1] = W[2, :, 2] = 1.0
    px, py, pz = positions[:, 0], positions[:, 1], positions[:, 2]
    W[3, :, 1], W[3, :, 2] = -pz, py  # rows 3..5: the cross-product matrix [p_i]x
    W[4, :, 0], W[4, :, 2] = pz, -px
    W[5, :, 0], W[5, :, 1] = -py, px
    return W.reshape(6, 3 * m)


def grasp_matrix(positions) -> np.ndarray:
    """Grasp matrix ``W = [E3 ... E3; P_1 ... P_m]`` (6, 3m), eqs. (2.13)-(2.15).

    ``W @ F`` is the wrench (force [N], moment [N m] about the object origin) that the
    stacked contact forces ``F`` (3m,) [N, object frame] exert on the object.

    >>> grasp_matrix(np.array([[1.0, 0, 0], [-1.0, 0, 0]])).shape
    (6, 6)
    """
    return _grasp_matrix(
        v.real_array(positions, "positions", shape=(None, 3), limit=v.MAGNITUDE_LIMIT)
    )


def _unit_rows(N: np.ndarray, name: str) -> np.ndarray:
    """Rows of N (k, 3) scaled to unit length without overflow or underflow; a row
    shorter than ``1e-12 max(1, max |N|)`` is refused as zero (FLRSInputError)."""
    big = np.max(np.abs(N), axis=1)
    bad = big == 0.0
    safe = np.where(bad, 1.0, big)
    U = N / safe[:, None]
    # |u|^2 summed x, y, z in this order (as _grasp_kernel.accept_grasp does: the same
    # grasp from lists or from arrays gets the same normals, bit for bit)
    lengths = np.where(
        bad, 1.0, np.sqrt(U[:, 0] * U[:, 0] + U[:, 1] * U[:, 1] + U[:, 2] * U[:, 2])
    )  # in [1, sqrt 3]
    floor = 1e-12 * max(1.0, float(np.max(big))) if big.size else 0.0
    tiny = bad | (safe <= floor / lengths)
    if np.any(tiny):
        i = int(np.flatnonzero(tiny)[0])
        raise FLRSInputError(
            name,
            f"normal of contact {i} has zero length; expected a nonzero inward normal",
            contact=i,
        )
    return U / lengths[:, None]


def _cross_rows(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Row-wise cross products ``a_i x b_i`` of (k, 3) arrays (np.cross costs ~15 us a call)."""
    return np.stack(
        [
            A[:, 1] * B[:, 2] - A[:, 2] * B[:, 1],
            A[:, 2] * B[:, 0] - A[:, 0] * B[:, 2],
            A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0],
        ],
        axis=1,
    )


def _contact_frames(N: np.ndarray) -> np.ndarray:
    """Frames (k, 3, 3) of the unit normals N (k, 3), all at once (see :func:`contact_frame`)."""
    k = N.shape[0]
    nx, ny, nz = N[:, 0], N[:, 1], N[:, 2]
    zero = np.zeros(k)
    # candidates[i, a] = n_i x e_a for the object axes a = x, y, z
    candidates = np.stack(
        [
            np.stack([zero, nz, -ny], axis=1),
            np.stack([-nz, zero, nx], axis=1),
            np.stack([ny, -nx, zero], axis=1),
        ],
        axis=1,
    )
    norms = np.sqrt(np.sum(candidates * candidates, axis=2))
    near_max = norms >= norms.max(axis=1, keepdims=True) - 1e-15
    best = 2 - np.argmax(near_max[:, ::-1], axis=1)  # the last axis on ties
    rows = np.arange(k)
    t1 = candidates[rows, best] / norms[rows, best][:, None]
    t2 = _cross_rows(t1, N)
    t2 /= np.sqrt(np.sum(t2 * t2, axis=1))[:, None]
    return np.stack([N, t1, t2], axis=2)


def contact_frame(normal) -> np.ndarray:
    """Contact frame ``T_i = [n_i t1_i t2_i]`` (3, 3), as ``cf_ini.m`` builds it.

    ``t1`` is the normalized cross product of the unit normal with the object axis
    (x, y or z) that gives the largest norm (the last one on ties, as MATLAB's
    ``max(find(...))``); ``t2 = t1 x n``.  FLRS results depend only on the normals,
    not on this tangent choice.

    Parameters
    ----------
    normal : (3,) nonzero vector, inward normal in the object frame (normalized here).

    Returns
    -------
    (3, 3) orthonormal matrix whose columns are ``n, t1, t2`` (object frame).
    """
    n = _unit_rows(v.real_array(normal, "normal", shape=(3,))[None, :], "normal")[0]
    return _contact_frames(n[None, :])[0]


def _internal_force_directions(positions: np.ndarray) -> np.ndarray:
    diff = positions[None, :, :] - positions[:, None, :]
    dist = np.linalg.norm(diff, axis=2)
    np.fill_diagonal(dist, 1.0)
    e = diff / dist[:, :, None]
    for i in range(positions.shape[0]):
        e[i, i] = 0.0
    return e


def internal_force_directions(positions) -> np.ndarray:
    """Unit vectors ``e_ij`` from contact i towards contact j (m, m, 3), ``gf_ini.m``.

    An internal force pair ``(+w e_ij at i, -w e_ij at j)`` exerts zero net force and
    zero moment (both act on the line through p_i and p_j), so it lies in the null
    space of ``W`` (eqs. 2.27-2.29).  The diagonal ``e_ii`` is zero.  ``positions``
    (m, 3) must be pairwise distinct.
    """
    P = v.real_array(positions, "positions", shape=(None, 3), limit=v.MAGNITUDE_LIMIT)
    dist = np.linalg.norm(P[None, :, :] - P[:, None, :], axis=2)
    np.fill_diagonal(dist, np.inf)
    if P.shape[0] > 1 and np.min(dist) == 0.0:
        ij = np.unravel_index(int(np.argmin(dist)), dist.shape)
        i, j = int(ij[0]), int(ij[1])
        raise FLRSInputError(
            "positions", f"contacts {min(i, j)} and {max(i, j)} coincide; expected distinct points"
        )
    return _internal_force_directions(P)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = (
        np.ascontiguousarray(a, dtype=np.float64)
        if a.dtype != np.bool_
        else np.ascontiguousarray(a)
    )
    a.setflags(write=False)
    return a


def _checked_inputs(positions, normals, friction, engagement, bidirectional):
    """Every check of :class:`Grasp` on any input: ``(P, unit N, mu, s, b, scale)`` as
    new float64 arrays (b bool), or FLRSInputError naming the argument and the problem."""
    P = v.real_array(positions, "positions", ndim=2, limit=v.MAGNITUDE_LIMIT)
    if P.shape[1:] != (3,):
        raise FLRSInputError("positions", f"expected shape (m, 3), got {P.shape}")
    m = P.shape[0]
    if m < 2:
        raise FLRSInputError("positions", f"a grasp needs at least 2 contacts, got {m}")
    N = v.real_array(normals, "normals", ndim=2)
    if N.shape != (m, 3):
        raise FLRSInputError(
            "normals", f"expected shape ({m}, 3) to match positions, got {N.shape}"
        )
    N = _unit_rows(N, "normals")

    v.refuse_masked(friction, "friction")
    try:
        scalar_friction = np.ndim(friction) == 0 and not isinstance(friction, (str, bytes))
    except Exception as exc:  # noqa: BLE001 (ragged lists, objects that refuse conversion)
        raise FLRSInputError("friction", f"could not be read as real numbers ({exc})") from None
    if scalar_friction:
        mu_val = v.real_scalar(
            friction if np.isscalar(friction) else np.asarray(friction).item(),
            "friction",
            low=0.0,
            low_inclusive=False,
            high=v.MAGNITUDE_LIMIT,
        )
        mu = np.full(m, mu_val)
    else:
        mu = v.real_array(friction, "friction", shape=(m,), limit=v.MAGNITUDE_LIMIT)
        if np.any(mu <= 0.0):
            i = int(np.flatnonzero(mu <= 0.0)[0])
            raise FLRSInputError(
                "friction", f"must be > 0 for every contact; contact {i} has {mu[i]}", contact=i
            )

    if engagement is None:
        s = np.ones(m)
    else:
        s = v.real_array(engagement, "engagement", shape=(m,))
        if np.any((s < 0.0) | (s > 1.0)):
            i = int(np.flatnonzero((s < 0.0) | (s > 1.0))[0])
            raise FLRSInputError(
                "engagement", f"must lie in [0, 1]; contact {i} has {s[i]}", contact=i
            )
    if bidirectional is None:
        b = np.zeros(m, dtype=bool)
    else:
        v.refuse_masked(bidirectional, "bidirectional")
        try:
            b_in = np.asarray(bidirectional)
        except Exception as exc:  # noqa: BLE001 (ragged lists and the like)
            raise FLRSInputError(
                "bidirectional", f"could not be read as an array of booleans ({exc})"
            ) from None
        if b_in.shape != (m,):
            raise FLRSInputError("bidirectional", f"expected shape ({m},), got {b_in.shape}")
        if b_in.dtype == np.bool_:
            b = b_in.copy()
        elif b_in.dtype.kind in "iu" and np.all((b_in == 0) | (b_in == 1)):
            b = b_in.astype(bool)
        else:
            raise FLRSInputError(
                "bidirectional", f"expected booleans, got dtype {b_in.dtype} values {b_in!r}"
            )

    centroid = P.mean(axis=0)
    scale = float(np.max(np.linalg.norm(P - centroid, axis=1)))
    if not np.isfinite(scale):
        raise FLRSInputError("positions", "coordinates too large: distances overflow")
    if scale == 0.0:
        raise FLRSInputError("positions", "all contacts coincide; expected distinct contact points")
    dist = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)
    np.fill_diagonal(dist, np.inf)
    if np.min(dist) <= COINCIDENT_TOLERANCE * scale:
        ij = np.unravel_index(int(np.argmin(dist)), dist.shape)
        i, j = int(ij[0]), int(ij[1])
        raise FLRSInputError(
            "positions",
            f"contacts {min(i, j)} and {max(i, j)} coincide (distance {dist[i, j]:.3g} m); "
            "expected distinct contact points",
        )

    return P, N, mu.astype(np.float64), s, b, scale


def _contact_values(value, name: str, m: int, *, allow_inf: bool = False) -> np.ndarray:
    """``value`` (a real scalar or (m,) array_like) as a new (m,) float64 array, every
    entry ``>= 0``, not NaN, and finite (or, with ``allow_inf``, ``+inf``) up to
    ``MAGNITUDE_LIMIT``; else FLRSInputError naming ``name`` and the first bad contact."""
    arr = v.real_array(value, name, finite=False)
    if arr.shape == ():
        arr = np.full(m, float(arr))
    elif arr.shape != (m,):
        raise FLRSInputError(name, f"expected a number or shape ({m},), got shape {arr.shape}")
    big = arr > v.MAGNITUDE_LIMIT
    if allow_inf:
        big &= ~np.isposinf(arr)
    bad = np.isnan(arr) | (arr < 0.0) | big
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        want = "a number >= 0 (inf for no ceiling)" if allow_inf else "a finite number >= 0"
        raise FLRSInputError(
            name,
            f"contact {i} has {float(arr[i])!r}; expected {want}, at most {v.MAGNITUDE_LIMIT:g}",
            contact=i,
        )
    return arr


def _model_inputs(m, b, min_normal_force, max_normal_force, torsional_friction):
    """The contact model's numbers (section "The contact model" of docs/design.md):
    ``(lo, hi, gamma)`` (m,) float64 [N, N, m] with defaults 0, +inf, 0, or
    FLRSInputError naming the field and the contact.  ``b`` (m,) bool: bi-directional
    contacts take no minimum and no torsional friction."""
    lo, hi, gamma = _default_model(m)
    if min_normal_force is not None:
        lo = _contact_values(min_normal_force, "min_normal_force", m)
    if max_normal_force is not None:
        hi = _contact_values(max_normal_force, "max_normal_force", m, allow_inf=True)
    if torsional_friction is not None:
        gamma = _contact_values(torsional_friction, "torsional_friction", m)
    if np.any(lo > hi):
        i = int(np.flatnonzero(lo > hi)[0])
        raise FLRSInputError(
            "min_normal_force",
            f"contact {i} has minimum {float(lo[i])!r} N above its max_normal_force "
            f"{float(hi[i])!r} N",
            contact=i,
        )
    for name, values in (("min_normal_force", lo), ("torsional_friction", gamma)):
        bad = b & (values != 0.0)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise FLRSInputError(
                name,
                f"contact {i} is bi-directional (no friction cone, appendix A.3) and takes "
                f"no {name}; got {float(values[i])!r} (pass 0 there)",
                contact=i,
            )
    return lo, hi, gamma


#: Read-only defaults (no force bounds, point contacts) shared by every grasp of up to
#: this many contacts: read-only views of read-only bases, which nobody can make
#: writable, so that the default case allocates nothing.
_SHARED_DEFAULTS = 64
_ZEROS = np.zeros(_SHARED_DEFAULTS)
_ZEROS.setflags(write=False)
_INFS = np.full(_SHARED_DEFAULTS, np.inf)
_INFS.setflags(write=False)


#: ``_default_model(m)`` for m up to _SHARED_DEFAULTS, made once (views of the above).
_DEFAULT_VIEWS = [(_ZEROS[:m], _INFS[:m], _ZEROS[:m]) for m in range(_SHARED_DEFAULTS + 1)]
_FALSE = np.zeros(_SHARED_DEFAULTS, dtype=bool)
_FALSE.setflags(write=False)
#: No contact bi-directional (the default), for m up to _SHARED_DEFAULTS (views).
_NO_FLAGS = [_FALSE[:m] for m in range(_SHARED_DEFAULTS + 1)]


def _no_flags(m: int) -> np.ndarray:
    """(m,) read-only False: no contact bi-directional."""
    return _NO_FLAGS[m] if m <= _SHARED_DEFAULTS else _readonly(np.zeros(m, dtype=bool))


def _default_model(m: int):
    """``(0, +inf, 0)`` as (m,) arrays: the point-contact model without bounds."""
    if m <= _SHARED_DEFAULTS:
        return _DEFAULT_VIEWS[m]
    # read-only like the shared ones (one array type for the compiled tables)
    return _readonly(np.zeros(m)), _readonly(np.full(m, np.inf)), _readonly(np.zeros(m))


def contact_model_arrays(grasp) -> tuple:
    """``(min_normal_force, max_normal_force, torsional_friction)`` of ``grasp``, each
    (m,) read-only float64: the three properties in one call (the exact solver's tables
    read them for every new grasp)."""
    if grasp._min_fn is None:
        return _default_model(grasp._m)
    return grasp._min_fn, grasp._max_fn, grasp._gamma


_EMPTY = np.empty(0)


def _accepted_inputs(positions, normals, friction, engagement, bidirectional):
    """The common case, checked by one compiled pass (``_grasp_kernel.grasp_buffer``,
    which also copies the numbers into the grasp's one array): float64 ndarrays of any
    layout (numba's dispatcher checks dtype, ndim and byte order; the pass checks the
    shapes and the alignment), friction a float or a float64 (m,) array, engagement and
    bidirectional omitted or (m,) arrays of the right types.  ``(buffer, b, scale)`` (both
    arrays the grasp's own, read-only), or None whenever anything is unusual or fails,
    so that :func:`_checked_inputs` decides and names the problem."""
    if type(positions) is not np.ndarray or type(normals) is not np.ndarray:
        return None
    if positions.ndim != 2:
        return None
    m = positions.shape[0]
    if type(friction) is float or type(friction) is np.float64:
        mu, mu_all = _EMPTY, float(friction)
    elif type(friction) is np.ndarray and friction.shape == (m,):
        mu, mu_all = friction, 0.0
    else:
        return None
    if engagement is None:
        s = _EMPTY
    elif type(engagement) is np.ndarray and engagement.shape == (m,):
        s = engagement
    else:
        return None
    if bidirectional is None:
        b = _no_flags(m)
    elif (
        type(bidirectional) is np.ndarray
        and bidirectional.dtype == np.bool_
        and bidirectional.shape == (m,)
    ):
        b = bidirectional.copy()
        b.setflags(write=False)
    else:
        return None
    fill = _tables.grasp_buffer()  # (compiled or loaded once: outside the try below)
    buf = np.empty(BUF_LEN * m)  # (made here: an array returned by a kernel costs more)
    try:
        ok, scale = fill(positions, normals, mu, mu_all, s, buf)
    except TypeError:  # numba's dispatcher: another dtype, ndim or byte order
        return None
    if not ok:
        return None
    buf.setflags(write=False)
    return buf, b, scale


def _buffer(P, N, mu, s) -> np.ndarray:
    """The grasp's one read-only array ``[P | N | mu | s]`` (8 m,), the layout of
    :func:`flrs_core._grasp_kernel.grasp_buffer`, from checked arrays."""
    buf = np.concatenate((P.ravel(), N.ravel(), mu, s)).astype(np.float64, copy=False)
    buf.setflags(write=False)
    return buf


def _buffer_view(k: int, doc: str) -> property:
    """Grasp's property for view ``k`` of :meth:`Grasp._views` (positions, normals,
    friction, engagement): the view kept in its slot, made on first access."""
    name = ("_positions", "_normals", "_friction", "_engagement")[k]

    def get(self) -> np.ndarray:
        a = getattr(self, name)
        return self._views()[k] if a is None else a

    return property(get, doc=doc)


def _derived(slot: str):
    """Decorator: a Grasp property whose value is computed on first use and kept in
    ``slot`` (idempotent: two threads may both compute it, either result stands)."""

    def wrap(make) -> property:
        @functools.wraps(make)
        def get(self):
            value = getattr(self, slot)
            if value is None:
                value = make(self)
                setattr(self, slot, value)
            return value

        return property(get)

    return wrap


class Grasp:
    """m frictional point contacts on a rigid object, in the object frame.

    Parameters
    ----------
    positions : (m, 3) array_like [m]
        Contact points in the object frame, m >= 2, pairwise distinct, coordinates of
        magnitude at most ``MAGNITUDE_LIMIT`` (1e50, so that no squared norm overflows).
    normals : (m, 3) array_like
        Inward surface normals (pointing into the object); normalized here.
    friction : float or (m,) array_like, default 0.4
        Coulomb friction coefficient 0 < mu <= 1e50 per contact (seed default 0.4).
    engagement : (m,) array_like in [0, 1], optional
        Appendix A.1 transition state s_i; 1 = fully engaged (default), 0 = carries no
        force.
    bidirectional : (m,) array_like of bool, optional
        Appendix A.3: True for a contact that can push and pull (no friction
        constraint).  Default all False.
    min_normal_force : float or (m,) array_like [N], optional
        Smallest normal force ``f_n,i = n_i . f_i`` an engaged contact with a friction
        cone must apply (the grip that holds an object at zero wrench); finite, >= 0,
        default 0.  A bi-directional contact takes none: a nonzero minimum there is
        refused (FLRSInputError), so pass an (m,) array with 0 at such contacts.
    max_normal_force : float or (m,) array_like [N], optional
        Largest normal force of an engaged contact with a friction cone, >= its minimum,
        ``inf`` for no ceiling (the default).  For a bi-directional contact it bounds
        the force magnitude ``||f_i||``.
    torsional_friction : float or (m,) array_like [m], optional
        Soft-finger coefficient gamma_i >= 0 (Murray, Li and Sastry 1994): contact i may
        also apply a moment tau_i [N m] about its normal with
        ``|tau_i| <= gamma_i f_n,i``, and the object's moment gains ``tau_i n_i``.
        Default 0 (a point contact); refused (nonzero) on bi-directional contacts.
        Bounds and soft fingers do not apply to a contact with engagement 0 (it
        carries nothing).

    Attributes
    ----------
    positions, normals, friction, engagement, bidirectional : read-only arrays
    min_normal_force, max_normal_force, torsional_friction : read-only (m,) arrays
    has_force_bounds, has_soft_contacts : bool, whether any contact has a bound other
        than (0, inf) or a torsional friction > 0
    m : int, number of contacts
    frames : (m, 3, 3) contact frames, columns ``(n_i, t1_i, t2_i)``
    grasp_matrix : (6, 3m) W, eq. (2.13)
    pinv : (3m, 6) W#, Moore-Penrose pseudoinverse of W, eq. (2.25)
    weighted_grasp_matrix : (6, 3m) ``W diag(s_i I3)`` (appendix A.1, ``main_fnl``'s Wt_W)
    weighted_pinv : (3m, 6) pseudoinverse of the weighted grasp matrix
    rank : int, rank of W (6 for a grasp that can in principle resist any wrench
        direction; 5 for two contacts)
    internal_directions : (m, m, 3) unit vectors e_ij, p_i towards p_j
    scale : float [m], largest distance of a contact from the centroid (for tolerances)
    frame : :class:`flrs_core.frame.GraspFrame`, the grasp's own frame

    The inputs are checked and W is built at construction; frames, pinv, the weighted
    matrices, rank and internal directions are computed on first use, so that a loop
    whose contacts move every tick and solves with the exact method pays for none.

    Examples
    --------
    >>> g = Grasp([[1, 0, 0], [-1, 0, 0]], [[-1, 0, 0], [1, 0, 0]], friction=0.4)
    >>> g.m, g.rank
    (2, 5)
    """

    __slots__ = (
        "_cache",  # per-grasp solver data (flrs_core.solver, flrs_core.exact), or None
        "_buf",  # read-only (8m,): positions, unit normals, friction, engagement
        "_positions",
        "_normals",
        "_friction",
        "_engagement",
        "_bidirectional",
        "_min_fn",
        "_max_fn",
        "_gamma",
        "_bounded",
        "_soft",
        "_frames",
        "_W",
        "_pinv",
        "_Ws",
        "_pinv_s",
        "_rank",
        "_e",
        "_scale",
        "_m",
        "_frame",
        "__weakref__",
    )
    # Derived on first use (None until then); declared for the type checker.
    _buf: np.ndarray
    _positions: np.ndarray | None
    _normals: np.ndarray | None
    _friction: np.ndarray | None
    _engagement: np.ndarray | None
    _W: np.ndarray | None
    _frames: np.ndarray | None
    _pinv: np.ndarray | None
    _Ws: np.ndarray | None
    _pinv_s: np.ndarray | None
    _rank: int | None
    _e: np.ndarray | None
    _frame: GraspFrame | None
    _min_fn: np.ndarray | None
    _max_fn: np.ndarray | None
    _gamma: np.ndarray | None
    _cache: dict | None

    def __init__(
        self,
        positions: ArrayLike,
        normals: ArrayLike,
        friction: ArrayLike = 0.4,
        *,
        engagement: ArrayLike | None = None,
        bidirectional: ArrayLike | None = None,
        min_normal_force: ArrayLike | None = None,
        max_normal_force: ArrayLike | None = None,
        torsional_friction: ArrayLike | None = None,
    ) -> None:
        held = _accepted_inputs(positions, normals, friction, engagement, bidirectional)
        if held is None:  # (every check, naming the problem)
            P, N, mu, s, b, scale = _checked_inputs(
                positions, normals, friction, engagement, bidirectional
            )
            held = _buffer(P, N, mu, s), _readonly(b), scale
        if min_normal_force is None and max_normal_force is None and torsional_friction is None:
            self._hold(*held)  # (today's model: nothing more to check)
            return
        model = _model_inputs(
            held[1].shape[0], held[1], min_normal_force, max_normal_force, torsional_friction
        )
        self._hold(*held, *model)

    def _hold(self, buf, b, scale, lo=None, hi=None, gamma=None) -> None:
        """Keep the grasp's read-only arrays - ``buf`` (8m,) ``[P | N | mu | s]``
        (:func:`_buffer`), ``b`` (m,) bool - and its size; every other array is a view
        or a derived table made on first use.  Used by ``__init__`` and by unpickling.
        ``lo, hi, gamma`` None: the default model (no bounds, point contacts), held as
        shared read-only views."""
        self._buf = buf
        self._m = b.shape[0]
        self._bidirectional = b
        self._scale = float(scale)
        if lo is None or hi is None or gamma is None:
            # today's model: the arrays are made on first access (read-only views)
            self._min_fn = self._max_fn = self._gamma = None
            self._bounded = self._soft = False
        else:
            self._min_fn = lo if not lo.flags.writeable else _readonly(lo)
            self._max_fn = hi if not hi.flags.writeable else _readonly(hi)
            self._gamma = gamma if not gamma.flags.writeable else _readonly(gamma)
            self._bounded = bool(np.any(lo != 0.0) or np.any(hi != np.inf))
            self._soft = bool(np.any(gamma != 0.0))
        # Views and tables made on first use (a loop whose contacts move every tick and
        # solves with the exact method needs none of them): see the properties below.
        self._positions = self._normals = self._friction = self._engagement = None
        self._W = self._frames = self._pinv = self._Ws = self._pinv_s = self._e = None
        self._rank = None
        self._frame = None
        self._cache = None

    # read-only views ---------------------------------------------------------------
    def _views(self) -> tuple:
        """The views of the buffer ``(positions, normals, friction, engagement)``, made
        at once on the first access to any of them (read-only, C-contiguous)."""
        m, buf = self._m, self._buf
        self._positions = P = buf[: 3 * m].reshape(m, 3)
        self._normals = N = buf[BUF_N * m : BUF_MU * m].reshape(m, 3)
        self._friction = mu = buf[BUF_MU * m : BUF_S * m]
        self._engagement = s = buf[BUF_S * m :]
        return P, N, mu, s

    positions = _buffer_view(0, "(m, 3) contact points [m], object frame")
    normals = _buffer_view(1, "(m, 3) inward unit normals, object frame")
    friction = _buffer_view(2, "(m,) Coulomb friction coefficients")
    engagement = _buffer_view(3, "(m,) engagement s_i in [0, 1] (A.1)")
    bidirectional = property(
        lambda self: self._bidirectional, doc="(m,) bi-directional flags (A.3)"
    )
    min_normal_force = property(
        lambda self: _default_model(self._m)[0] if self._min_fn is None else self._min_fn,
        doc="(m,) smallest normal force [N] of each engaged cone contact (default 0)",
    )
    max_normal_force = property(
        lambda self: _default_model(self._m)[1] if self._max_fn is None else self._max_fn,
        doc="(m,) largest normal force [N] (force magnitude for bi-directional contacts); "
        "inf = no ceiling (default)",
    )
    torsional_friction = property(
        lambda self: _default_model(self._m)[2] if self._gamma is None else self._gamma,
        doc="(m,) soft-finger coefficient gamma_i [m]: |tau_i| <= gamma_i f_n,i (0 = point "
        "contact, the default)",
    )
    has_force_bounds = property(
        lambda self: self._bounded,
        doc="True if some contact has normal force bounds other than (0, inf)",
    )
    has_soft_contacts = property(
        lambda self: self._soft, doc="True if some contact has torsional friction > 0"
    )
    scale = property(lambda self: self._scale, doc="grasp size [m] (max distance from centroid)")
    m = property(lambda self: self._m, doc="number of contacts")

    # derived on first use (_derived)
    @_derived("_W")
    def grasp_matrix(self) -> np.ndarray:
        """(6, 3m) grasp matrix W, eq. (2.13)."""
        return _readonly(_grasp_matrix(self.positions))

    @_derived("_frames")
    def frames(self) -> np.ndarray:
        """(m, 3, 3) contact frames, columns (n, t1, t2) (``cf_ini.m``)."""
        return _readonly(_contact_frames(self.normals))

    @_derived("_pinv")
    def pinv(self) -> np.ndarray:
        """(3m, 6) pseudoinverse W#, eq. (2.25)."""
        return _readonly(np.linalg.pinv(self.grasp_matrix))

    @_derived("_Ws")
    def weighted_grasp_matrix(self) -> np.ndarray:
        """(6, 3m) W diag(s_i I3), appendix A.1."""
        return _readonly(self.grasp_matrix * np.repeat(self.engagement, 3)[None, :])

    @_derived("_pinv_s")
    def weighted_pinv(self) -> np.ndarray:
        """(3m, 6) pseudoinverse of the weighted W (A.1)."""
        if np.all(self.engagement == 1.0):  # the weighted W is W itself, bit for bit
            return self.pinv
        return _readonly(np.linalg.pinv(self.weighted_grasp_matrix))

    @_derived("_rank")
    def rank(self) -> int:
        """Rank of W (6 for a grasp that can resist every wrench direction, 5 for two
        contacts)."""
        return int(np.linalg.matrix_rank(self.grasp_matrix))

    @_derived("_frame")
    def frame(self) -> GraspFrame:
        """The grasp's own frame (:mod:`flrs_core.frame`): centre [m], length [m] and
        the contact positions there, in which every solver and :func:`certify` work."""
        return make_frame(self.positions, self.engagement, self._scale, self.torsional_friction)

    @_derived("_e")
    def internal_directions(self) -> np.ndarray:
        """(m, m, 3) unit vectors e_ij from p_i towards p_j (``gf_ini.m``)."""
        return _readonly(_internal_force_directions(self.positions))

    def _shared_copy(self) -> Grasp:
        """This grasp as a new object of its class that shares every array and derived
        table but has an empty ``_cache`` (a :class:`flrs_core.Solver`'s own kernel
        inputs and result pages).  A subclass's own slots are shared too."""
        cls = type(self)
        t = cls.__new__(cls)
        t._cache = None
        t._buf, t._m, t._scale = self._buf, self._m, self._scale
        t._bidirectional, t._bounded, t._soft = self._bidirectional, self._bounded, self._soft
        t._min_fn, t._max_fn, t._gamma = self._min_fn, self._max_fn, self._gamma
        t._positions, t._normals = self._positions, self._normals
        t._friction, t._engagement = self._friction, self._engagement
        t._W, t._frames, t._pinv = self._W, self._frames, self._pinv
        t._Ws, t._pinv_s, t._rank = self._Ws, self._pinv_s, self._rank
        t._e, t._frame = self._e, self._frame
        if cls is not Grasp:  # a subclass's own fields
            for name in _subclass_slots(cls):
                if hasattr(self, name):
                    setattr(t, name, getattr(self, name))
            if hasattr(self, "__dict__"):
                t.__dict__.update(self.__dict__)
        return t

    def __reduce__(self):
        # Rebuilt read-only and bit for bit (no second normalization); the derived
        # arrays are computed again on first use, from the same numbers.
        return _restore_grasp, (
            self.positions,
            self.normals,
            self.friction,
            self.engagement,
            self._bidirectional,
            self._scale,
            *((self._min_fn, self._max_fn, self._gamma) if self._bounded or self._soft else ()),
        )

    def model_options(self) -> dict:
        """The contact-model keywords of this grasp (``min_normal_force``,
        ``max_normal_force``, ``torsional_friction``; empty for today's model), for
        building a related grasp: ``Grasp(P, N, mu, **g.model_options())``."""
        if not (self._bounded or self._soft):
            return {}
        return {
            "min_normal_force": self.min_normal_force,
            "max_normal_force": self.max_normal_force,
            "torsional_friction": self.torsional_friction,
        }

    def with_engagement(self, engagement) -> Grasp:
        """The same contacts with another engagement vector (appendix A.1)."""
        return Grasp(
            self.positions,
            self.normals,
            self.friction,
            engagement=engagement,
            bidirectional=self._bidirectional,
            **self.model_options(),
        )

    def __repr__(self) -> str:
        model = ""
        if self._bounded:
            model += (
                f", min_normal_force={np.array2string(self.min_normal_force, precision=3)}"
                f", max_normal_force={np.array2string(self.max_normal_force, precision=3)}"
            )
        if self._soft:
            model += f", torsional_friction={np.array2string(self.torsional_friction, precision=3)}"
        return (
            f"Grasp(m={self._m}, rank={self.rank}, "
            f"friction={np.array2string(self.friction, precision=3)}, "
            f"engagement={np.array2string(self.engagement, precision=3)}, "
            f"bidirectional={np.array2string(self._bidirectional)}{model})"
        )


_SUBCLASS_SLOTS: dict[type, tuple[str, ...]] = {}


def _subclass_slots(cls: type) -> tuple[str, ...]:
    """The slots that the subclasses of Grasp in ``cls.__mro__`` add (kept per class)."""
    names = _SUBCLASS_SLOTS.get(cls)
    if names is None:
        added = (k for k in cls.__mro__ if k is not Grasp and issubclass(k, Grasp))
        skip = ("__weakref__", "__dict__")
        names = tuple(n for k in added for n in getattr(k, "__slots__", ()) if n not in skip)
        _SUBCLASS_SLOTS[cls] = names
    return names


def _restore_grasp(P, N, mu, s, b, scale, lo=None, hi=None, gamma=None) -> Grasp:
    """Unpickle a Grasp: copies of its checked arrays and its size (no check again).
    ``lo, hi, gamma`` (the contact model) are absent from pickles of older versions."""
    g = Grasp.__new__(Grasp)
    model = () if lo is None else tuple(np.array(a, dtype=np.float64) for a in (lo, hi, gamma))
    buf = _buffer(np.asarray(P), np.asarray(N), np.asarray(mu), np.asarray(s))
    g._hold(buf, _readonly(np.array(b, dtype=bool)), scale, *model)
    return g


def sphere_positions(azimuth_deg, elevation_deg, radius=1.0) -> np.ndarray:
    """Points on a sphere from azimuth/elevation in degrees, as in eq. (7.1) and ``cf_ini.m``.

    ``p = radius * (sin az cos el, sin el, cos az cos el)``: azimuth measured from the
    z axis in the z-x plane, elevation towards +y.  Returns (m, 3) [m].
    """
    az = np.deg2rad(v.real_array(azimuth_deg, "azimuth_deg", ndim=1))
    el = np.deg2rad(v.real_array(elevation_deg, "elevation_deg", ndim=1))
    if az.shape != el.shape:
        raise FLRSInputError(
            "elevation_deg", f"expected shape {az.shape} to match azimuth_deg, got {el.shape}"
        )
    r = v.real_scalar(radius, "radius", low=0.0, low_inclusive=False, high=v.MAGNITUDE_LIMIT)
    return r * np.column_stack((np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)))


def sphere_grasp(azimuth_deg, elevation_deg, radius=1.0, friction=0.4, **kwargs) -> Grasp:
    """A grasp on a sphere centred at the object origin with inward normals ``-p/|p|``.

    >>> sphere_grasp([90, 0, -90], [0, -90, 0]).m
    3
    """
    U = sphere_positions(azimuth_deg, elevation_deg, 1.0)
    r = v.real_scalar(radius, "radius", low=0.0, low_inclusive=False, high=v.MAGNITUDE_LIMIT)
    return Grasp(r * U, -U, friction, **kwargs)


#: The seed's sphere contact angles (azimuth, elevation) [deg], eq. (7.1); 3, 4 and 5
#: contacts use the first 3, 4 and 5.
SEED_SPHERE_ANGLES = ((90.0, 0.0), (0.0, -90.0), (-90.0, 0.0), (0.0, 45.0), (180.0, 45.0))


def _seed_grasp(m: int) -> Grasp:
    az, el = zip(*SEED_SPHERE_ANGLES[:m])
    return sphere_grasp(az, el)


#: The seed's 3-, 4- and 5-contact unit-sphere grasps (eq. 7.1), friction 0.4.
class _SeedGrasps(Mapping):
    """``{3: Grasp, 4: Grasp, 5: Grasp}``, built on first use: building a Grasp runs a
    compiled check, and importing flrs_core must not compile (see docs/design.md)."""

    _grasps: dict = {}

    def __getitem__(self, m):
        if not self._grasps:
            self._grasps.update((k, _seed_grasp(k)) for k in (3, 4, 5))
        return self._grasps[m]

    def __iter__(self):
        return iter((3, 4, 5))

    def __len__(self):
        return 3

    def __repr__(self):
        return "SEED_GRASPS{3, 4, 5}"


#: The seed's 3-, 4- and 5-contact unit spheres (eq. 7.1), mu = 0.4.
SEED_GRASPS = _SeedGrasps()

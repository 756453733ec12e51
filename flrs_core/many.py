"""Many grasps in one call: :func:`solve_many`.

For grasp planners and dataset builders, who evaluate millions of candidate grasps,
each against one wrench or a set of them.  One compiled loop
(:mod:`flrs_core._many_kernel`) does, per grasp, what
``solve(Grasp(P[i], N[i], mu[i], ...), Q[i, j], method=...)`` does through Python - the
grasp's checks, the solver's per-grasp tables and the solve - without the GIL, on worker
threads that take blocks of grasps in turn.  Row (i, j) of the answer is that call's
result, bit for bit; rows the compiled loop cannot finish are re-solved by that very call
(see :func:`solve_many`).

>>> import numpy as np
>>> P = np.array([[[1.0, 0, 0], [-1, 0, 0], [0, 1, 0]]])
>>> r = solve_many(P, -P, 0.5, [0.0, -1.0, 0, 0, 0, 0])
>>> r.status.tolist(), r.forces.shape
(['converged'], (1, 3, 3))
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from . import _many_kernel as mk
from . import _model_layout as layout
from . import _validation as v
from .errors import FLRSInputError
from .grasp import Grasp
from .result import METHOD_DTYPE, STATUS_DTYPE, Status

__all__ = ["ManyResult", "solve_many", "MANY_METHODS", "default_workers"]

#: Methods of :func:`solve_many` (each in one compiled loop).
MANY_METHODS = ("optimal", "flrs")
#: Fewest grasps per block of the compiled loop (below, fewer threads are used).
MIN_BLOCK = 256
#: Blocks per worker thread when there are several: each thread takes the next block
#: when it finishes one, so a slow core or a run of hard grasps does not hold the rest.
BLOCKS_PER_WORKER = 16


class ManyResult(NamedTuple):
    """Results of :func:`solve_many`: arrays, one row per grasp (and per wrench).

    Shapes are for k grasps of m contacts and wrenches given as (6,) or (k, 6); for
    wrenches (k, n, 6) every array has an extra axis n after k.

    Attributes
    ----------
    forces : (k, m, 3) [N], object frame.
    status : (k,) str, :class:`~flrs_core.result.Status` values.
    converged : (k,) bool.
    iterations : (k,) int.
    residual : (k,) ``||W F - Q||`` [N, N m].
    margins : (k, m) [N], friction margins (as ``SolveResult.friction_margin``).
    method : (k,) str, the solver that answered (``"clarabel"`` where the exact kernel
        fell back to it).
    torques : (k, m) [N m], the soft contacts' torsional moments about their normals
        (as ``SolveResult.torques``; zeros for point contacts).
    capacity : (k,), :func:`flrs_core.wrench_capacity` of the grasp and the row's wrench
        when asked for (``capacity=True``), else NaN.
    """

    forces: np.ndarray
    status: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    margins: np.ndarray
    method: np.ndarray
    torques: np.ndarray
    capacity: np.ndarray


def default_workers() -> int:
    """Worker threads :func:`solve_many` uses by default: the cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _first_bad(arr: np.ndarray, bad: np.ndarray, name: str, what: str, second="contact"):
    """FLRSInputError naming the grasp (and contact or wrench) of the first True of ``bad``."""
    idx = tuple(int(x) for x in np.argwhere(bad)[0])
    where = f"grasp {idx[0]}"
    if len(idx) > 1 and (second == "contact" or arr.shape[1] > 1):
        where += f", {second} {idx[1]}"
    return FLRSInputError(name, f"{where}: {what}, got {arr[idx].item()!r}")


def _finite(a: np.ndarray) -> bool:
    """Every entry of the float array ``a`` finite, read from its smallest and largest
    (a NaN makes both NaN, an infinity one of them): two passes and no temporary arrays,
    where ``np.isfinite(a).all()`` makes two of ``a``'s size.  The slow test runs only
    to name the bad entry."""
    return a.size == 0 or bool(np.isfinite(a.min()) and np.isfinite(a.max()))


def _own(a: np.ndarray) -> np.ndarray:
    """``a`` as a writable C-contiguous array (a copy unless it is one already): the
    compiled loop has one signature, and read-only arrays would be another."""
    if a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, order="C")


def _per_contact(value, name, k, m, dtype=np.float64):
    """``value`` broadcast (numpy rules) to (k, m), C-contiguous, checked finite."""
    try:
        arr = np.asarray(value, dtype=dtype)
        out = _own(np.broadcast_to(arr, (k, m)))
    except (TypeError, ValueError) as exc:
        raise FLRSInputError(
            name, f"expected a scalar or an array broadcastable to (k, m) = ({k}, {m}); {exc}"
        ) from None
    if dtype is np.float64 and not _finite(out):
        raise _first_bad(out, ~np.isfinite(out), name, "must be finite")
    return out


#: The contact model's keywords (as :class:`flrs_core.Grasp`'s) and their defaults.
MODEL_FIELDS = (
    ("min_normal_force", 0.0),
    ("max_normal_force", math.inf),
    ("torsional_friction", 0.0),
)


def _model_rows(value, name, k, m, default):
    """A contact-model field (``min_normal_force`` [N], ``max_normal_force`` [N] or
    ``torsional_friction`` [m]) as a C-contiguous float64 array of shape (1, m) (scalar or
    (m,): every grasp the same; the compiled loop reads its one row) or (k, m); checked as
    :class:`flrs_core.Grasp` checks it (>= 0, not NaN, at most 1e50; ``+inf`` allowed
    for the ceiling only).  ``value`` None: the default, one row."""
    if value is None:
        return np.full((1, m), default)
    try:
        arr = np.asarray(value, dtype=np.float64)
        out = _own(np.broadcast_to(arr, (1, m) if arr.ndim <= 1 else (k, m)))
    except (TypeError, ValueError) as exc:
        raise FLRSInputError(
            name, f"expected a scalar or an array broadcastable to (k, m) = ({k}, {m}); {exc}"
        ) from None
    big = out > v.MAGNITUDE_LIMIT
    if default == math.inf:
        big &= ~np.isposinf(out)
    bad = np.isnan(out) | (out < 0.0) | big
    if bad.any():
        want = (
            "a number >= 0 (inf for no ceiling)" if default == math.inf else "a finite number >= 0"
        )
        raise _first_bad(
            np.broadcast_to(out, (k, m)),
            np.broadcast_to(bad, (k, m)),
            name,
            f"expected {want}, at most {v.MAGNITUDE_LIMIT:g}",
        )
    return out


def _contact_model(k, m, b, given):
    """``(lo, hi, gamma)`` of :func:`_model_rows` from the keywords ``given`` (name ->
    value or None), with Grasp's two cross checks: minimum <= ceiling, and no minimum or
    torsional friction on a bi-directional contact (``b`` (k, m) bool)."""
    lo, hi, gamma = (_model_rows(given[f], f, k, m, d) for f, d in MODEL_FIELDS)
    bad = lo > hi
    if bad.any():
        shape = np.broadcast_shapes(lo.shape, hi.shape)
        i, j = (int(x) for x in np.argwhere(bad)[0])
        raise FLRSInputError(
            "min_normal_force",
            f"grasp {i}, contact {j}: minimum {np.broadcast_to(lo, shape)[i, j].item()!r} N "
            f"above its max_normal_force {np.broadcast_to(hi, shape)[i, j].item()!r} N",
        )
    for name, values in (("min_normal_force", lo), ("torsional_friction", gamma)):
        bad = b & (values != 0.0)
        if bad.any():
            raise _first_bad(
                np.broadcast_to(values, (k, m)),
                bad,
                name,
                "a bi-directional contact (no friction cone, appendix A.3) takes none "
                "(pass 0 there)",
            )
    return lo, hi, gamma


def _geometry(positions, normals):
    P = v.real_array(positions, "positions", ndim=3, finite=False)
    if P.shape[2] != 3 or P.shape[1] < 2:
        raise FLRSInputError("positions", f"expected shape (k, m, 3) with m >= 2, got {P.shape}")
    k, m = P.shape[:2]
    try:
        N = np.broadcast_to(np.asarray(normals, dtype=np.float64), P.shape)
    except (TypeError, ValueError) as exc:
        raise FLRSInputError("normals", f"expected shape {P.shape} like positions; {exc}") from None
    P = _own(P)
    N = _own(N)
    for arr, name in ((P, "positions"), (N, "normals")):
        if not _finite(arr):
            raise _first_bad(arr, ~np.isfinite(arr), name, "must be finite")
    return P, N, k, m


def _wrench_rows(wrenches, k):
    Q = v.real_array(wrenches, "wrenches", finite=False)
    if Q.ndim not in (1, 2, 3) or Q.shape[-1] != 6 or (Q.ndim > 1 and Q.shape[0] not in (1, k)):
        raise FLRSInputError(
            "wrenches", f"expected shape (6,), ({k}, 6) or ({k}, n, 6), got {Q.shape}"
        )
    squeeze = Q.ndim < 3
    Q3 = Q.reshape((1, 1, 6)) if Q.ndim == 1 else (Q[:, None, :] if Q.ndim == 2 else Q)
    if Q3.shape[0] != k:  # (else a view of real_array's own copy: _own copies no more)
        Q3 = np.broadcast_to(Q3, (k,) + Q3.shape[1:])
    Q3 = _own(Q3)
    lim = v.MAGNITUDE_LIMIT
    if not (Q3.size == 0 or (-lim <= Q3.min() and Q3.max() <= lim)):  # (NaN: False)
        raise _first_bad(
            Q3,
            ~(np.abs(Q3) <= lim),
            "wrenches",
            f"must be finite and of magnitude <= {v.MAGNITUDE_LIMIT:g}",
            "wrench",
        )
    return Q3, squeeze


def _blocks(k: int, workers: int):
    """Contiguous ``(lo, hi)`` blocks of the k grasps, in order: one for one worker,
    else up to ``BLOCKS_PER_WORKER`` per worker, each of at least ``MIN_BLOCK`` grasps
    (one block when k is smaller)."""
    n = 1 if workers == 1 else max(1, min(workers * BLOCKS_PER_WORKER, k // MIN_BLOCK))
    edges = [round(k * b / n) for b in range(n + 1)]
    return [(edges[b], edges[b + 1]) for b in range(n)]


def _run(kernel, k, workers, *args):
    """``kernel(lo, hi, *args)`` over the blocks of :func:`_blocks`, on ``workers``
    threads that each take the next block when done (the kernels release the GIL; every
    row is written by its block alone, so the result does not depend on the order)."""
    blocks = _blocks(k, workers)
    if len(blocks) == 1:
        kernel(0, k, *args)
        return
    with ThreadPoolExecutor(max_workers=min(workers, len(blocks))) as pool:
        futures = [pool.submit(kernel, lo, hi, *args) for lo, hi in blocks]
        try:
            for f in futures:
                f.result()
        except BaseException:  # (an error, or Ctrl-C: the blocks not started are dropped)
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def _grasp(P, N, mu, s, b, i, model=None) -> Grasp:
    """Grasp i, as the user's own loop would build it; its input errors name the row.
    ``model`` the contact model's keywords as given (name -> None or the checked
    (1, m) / (k, m) array of :func:`_contact_model`)."""
    kw = {}
    for name, arr in (model or {}).items():
        if arr is not None:
            kw[name] = arr[i if arr.shape[0] > 1 else 0]
    try:
        return Grasp(P[i], N[i], mu[i], engagement=s[i], bidirectional=b[i], **kw)
    except FLRSInputError as exc:
        raise FLRSInputError(exc.argument, f"grasp {i}: {exc}") from None


def _store_row(r, i, j, F, margins, torques, status, method, info) -> None:
    """Row ``(i, j)`` of the outputs from ``r``, the single path's result for a row the
    compiled loop left to Python: forces (m, 3) [N], margins (m,) [N], torques (m,)
    [N m], status, method, iterations and residual (``info[i, j, 1:3]``)."""
    F[i, j] = r.forces
    margins[i, j] = r.friction_margin
    torques[i, j] = r.torques
    status[i, j] = r.status.value
    method[i, j] = r.method
    info[i, j, 1] = r.iterations
    info[i, j, 2] = r.residual


def _exact_options(k, m, options):
    from . import exact

    unknown = set(options) - {"cone_shift", "weights", "max_iterations", "tol"}
    if unknown:
        raise FLRSInputError(
            sorted(unknown)[0],
            "unknown option for solve_many(method="
            "'optimal'); valid: cone_shift, weights, max_iterations, tol",
        )
    shift = float(exact._check_shift(options.get("cone_shift", 0.0)))
    it, tol = exact._check_limits(
        options.get("max_iterations", exact.MAX_ITERATIONS), options.get("tol", exact.DEFAULT_TOL)
    )
    weights = options.get("weights")
    if weights is None:
        W = np.ones((k, m))
    else:
        W = _per_contact(weights, "weights", k, m)
        bad = ~(W > 0.0)
        if bad.any():
            raise _first_bad(W, bad, "weights", "must be > 0")
    return shift, it, tol, weights is not None, W


def _solve_optimal_many(P, N, mu, s, b, Q, workers, options, model, lo, hi, gamma):
    from .api import solve

    k, m = P.shape[:2]
    n = Q.shape[1]
    shift, max_it, tol, weighted, W = _exact_options(k, m, options)
    F = np.zeros((k, n, m, 3))
    torques = np.zeros((k, n, m))
    margins = np.zeros((k, n, m))
    info = np.zeros((k, n, mk.INFO_COLUMNS))
    inputs = (P, N, mu, s, b, W, weighted, lo, hi, gamma, Q, shift, max_it, tol)
    _run(mk.optimal_rows, k, workers, *inputs, F, margins, info, torques)
    code = info[..., 0].astype(np.int64)
    status = np.full((k, n), Status.CONVERGED.value, dtype=STATUS_DTYPE)
    method = np.full((k, n), "optimal", dtype=METHOD_DTYPE)
    # infeasible rows come back only when their certificate passed the single path's
    # second test (_dual_kernel.certificate_verdict, in the loop); the rest go to Python
    status[code == layout.CODE_INFEASIBLE] = Status.INFEASIBLE.value
    python = (code != layout.CODE_CONVERGED) & (code != layout.CODE_INFEASIBLE)
    # Everything else: the public single-grasp call itself (Grasp checks that name the
    # problem, the exact solver's fallbacks), so that every row is what it returns.
    rows = np.argwhere(python)
    grasp_i, g = -1, None
    opts = {key: val for key, val in options.items() if key != "weights"}
    for i, j in rows.tolist():
        if i != grasp_i:
            grasp_i, g = i, _grasp(P, N, mu, s, b, i, model)
        if weighted:
            opts["weights"] = W[i]
        r = solve(g, Q[i, j], method="optimal", **opts)
        _store_row(r, i, j, F, margins, torques, status, method, info)
    its = info[..., 1].astype(np.int64)
    return F, status, its, info[..., 2].copy(), margins, method, torques


def _solve_flrs_many(P, N, mu, s, b, Q, workers, options, model, lo, hi, gamma):
    """FLRS in the compiled loop (:func:`_many_kernel.flrs_rows`); rows it leaves
    (``CODE_PYTHON``) are re-solved by ``solve`` itself.  Options that the loop cannot
    take - ``convergence_offset="auto"`` (dX from each grasp's friction) - and soft
    fingers (refused, with the error the looped call gives) go grasp by grasp:
    :func:`_solve_flrs_looped`."""
    from . import _flrs_driver as D
    from .api import solve

    if isinstance(options.get("convergence_offset"), str) or bool(np.any(gamma != 0.0)):
        return _solve_flrs_looped(P, N, mu, s, b, Q, options, model)
    params = D.params(options)
    if params.history:
        raise FLRSInputError(
            "history", "history=True is not supported by solve_many (no history column); use solve"
        )
    k, m = P.shape[:2]
    n = Q.shape[1]
    F = np.zeros((k, n, m, 3))
    margins = np.zeros((k, n, m))
    info = np.zeros((k, n, mk.FLRS_INFO_COLUMNS))
    inputs = (P, N, mu, s, b, lo, hi, Q, params.fpar, params.ipar)
    _run(mk.flrs_rows, k, workers, *inputs, F, margins, info)
    code = info[..., 0].astype(np.int64)
    python = code == mk.CODE_PYTHON
    status = D._STATUS_STRINGS[np.where(python, 0, code)]
    method = np.full((k, n), "flrs", dtype=METHOD_DTYPE)
    torques = np.zeros((k, n, m))
    grasp_i, g = -1, None
    for i, j in np.argwhere(python).tolist():
        if i != grasp_i:
            grasp_i, g = i, _grasp(P, N, mu, s, b, i, model)
        r = solve(g, Q[i, j], method="flrs", **options)
        _store_row(r, i, j, F, margins, torques, status, method, info)
    return F, status, info[..., 1].astype(np.int64), info[..., 2].copy(), margins, method, torques


def _solve_flrs_looped(P, N, mu, s, b, Q, options, model):
    """FLRS grasp by grasp: ``solve_batch`` (one compiled call over the grasp's wrenches)
    after the Python per-grasp set-up of :func:`flrs_core.solve`."""
    from .api import solve_batch

    k, m = P.shape[:2]
    n = Q.shape[1]
    F = np.zeros((k, n, m, 3))
    margins = np.zeros((k, n, m))
    status = np.empty((k, n), dtype=STATUS_DTYPE)
    method = np.empty((k, n), dtype=METHOD_DTYPE)
    its = np.zeros((k, n), dtype=np.int64)
    res = np.zeros((k, n))
    torques = np.zeros((k, n, m))
    for i in range(k):
        r = solve_batch(_grasp(P, N, mu, s, b, i, model), Q[i], method="flrs", **options)
        F[i], margins[i], status[i], method[i] = r.forces, r.friction_margin, r.status, r.method
        its[i], res[i], torques[i] = r.iterations, r.residual, r.torques
    return F, status, its, res, margins, method, torques


def _capacities(P, N, mu, s, b, Q, model, shift):
    """:func:`flrs_core.wrench_capacity` of every row (k, n), as ``solve(...,
    capacity=True)`` reports it: grasp by grasp in Python (one Grasp per grasp; the
    compiled capacity kernel or Clarabel per row), not in the compiled loop."""
    from .model import wrench_capacity

    k, n = Q.shape[:2]
    cap = np.empty((k, n))
    for i in range(k):
        g = _grasp(P, N, mu, s, b, i, model)
        for j in range(n):
            cap[i, j] = wrench_capacity(g, Q[i, j], cone_shift=shift)
    return cap


def solve_many(
    positions: ArrayLike,
    normals: ArrayLike,
    friction: ArrayLike,
    wrenches: ArrayLike,
    method: str = "optimal",
    *,
    engagement: ArrayLike | None = None,
    bidirectional: ArrayLike | None = None,
    min_normal_force: ArrayLike | None = None,
    max_normal_force: ArrayLike | None = None,
    torsional_friction: ArrayLike | None = None,
    capacity: bool = False,
    workers: int | None = None,
    **options: Any,
) -> ManyResult:
    """Contact forces for k grasps at once; row i is ``solve(Grasp(P[i], N[i], mu[i],
    engagement=s[i], bidirectional=b[i], min_normal_force=lo[i], ...), Q[i],
    method=method, capacity=capacity, **options)``, bit for bit.

    Parameters
    ----------
    positions : (k, m, 3) [m], contact points, object frame (each grasp its own).
    normals : (k, m, 3), inward normals (normalized here), broadcast to positions' shape.
    friction : per-contact Coulomb coefficients, broadcast (numpy rules) to (k, m): a
        scalar, (m,), (k, 1) or (k, m).
    wrenches : (6,) one wrench for every grasp, (k, 6) one per grasp, or (k, n, 6) n per
        grasp; ``(force [N], moment [N m])`` at the object origin, finite, magnitude <=
        1e50.
    method : ``"optimal"`` (the exact minimum-norm solver, cold start) or ``"flrs"``
        (:func:`flrs_core.solve`'s default), each in one compiled loop.  ``"flrs"`` with
        ``convergence_offset="auto"`` (dX from each grasp's friction) runs grasp by
        grasp through Python instead (about 0.1-0.2 ms a grasp; ``workers`` ignored).
    engagement : per-contact s in [0, 1], broadcast to (k, m); default 1.  Grasps with
        fewer contacts than m are padded with contacts of engagement 0 (which carry no
        force); the padding must still pass :class:`~flrs_core.Grasp`'s checks
        (distinct points, nonzero normals), as in the single call.
    bidirectional : per-contact bool, broadcast to (k, m); default False.
    min_normal_force, max_normal_force : per-contact normal force bounds [N] (the
        ceiling may be ``inf``), broadcast to (k, m); default 0 and inf.
    torsional_friction : per-contact soft-finger coefficient gamma [m] (``|tau| <=
        gamma f_n``), broadcast to (k, m); default 0 (point contacts).  The three are
        checked as :class:`~flrs_core.Grasp` checks them (the error names the grasp
        and contact); ``"flrs"`` refuses soft fingers, as :func:`flrs_core.solve` does.
    capacity : bool, also report :func:`flrs_core.wrench_capacity` of each row
        (``ManyResult.capacity``; NaN when False).  Computed grasp by grasp in Python
        (a Grasp per grasp and the capacity kernel or Clarabel per row): tens of
        microseconds a row, far slower than the solve.
    workers : int >= 1, threads (default :func:`default_workers`, every core).  The
        results do not depend on it.
    **options : the method's options.  ``"optimal"``: ``cone_shift`` [N], ``weights``
        (per contact, broadcast to (k, m)), ``max_iterations``, ``tol``
        (:func:`exact.solve_optimal`).  ``"flrs"``: those of :func:`flrs_core.solve`.

    Returns
    -------
    ManyResult of arrays (see there); with wrenches (k, n, 6) each has an axis n after k.

    Raises
    ------
    FLRSInputError naming the argument, and the grasp (and contact or wrench) for a bad
    value, e.g. ``positions: grasp 7, contact 2: must be finite, got nan``.

    Notes
    -----
    ``"optimal"``: the compiled loop answers converged rows and infeasible rows whose
    certificate passes the single path's second test.  Every other row (a grasp the
    compiled acceptance pass does not accept outright, no convergence, a numerical
    failure that sends the single path to Clarabel) is re-solved by ``solve`` itself,
    in Python - rare on real grasps, but at Python speed.  ``"flrs"``: the compiled loop
    answers every row but those of a grasp the acceptance pass refuses and wrenches
    outside the engaged contacts' range (the single path's verdict there is the exact
    solver's), which ``solve`` re-solves.
    """
    if not isinstance(method, str) or method not in MANY_METHODS:
        raise FLRSInputError("method", f"expected one of {MANY_METHODS}, got {method!r}")
    if workers is None:
        workers = default_workers()
    workers = v.integer(workers, "workers", low=1)
    P, N, k, m = _geometry(positions, normals)
    mu = _per_contact(friction, "friction", k, m)
    s = _per_contact(1.0 if engagement is None else engagement, "engagement", k, m)
    try:
        b = _own(
            np.broadcast_to(np.asarray(False if bidirectional is None else bidirectional), (k, m))
        )
    except ValueError as exc:
        raise FLRSInputError(
            "bidirectional", f"expected bools broadcastable to ({k}, {m}); {exc}"
        ) from None
    if b.dtype != np.bool_:
        if b.dtype.kind not in "iu" or not np.all((b == 0) | (b == 1)):
            raise FLRSInputError("bidirectional", f"expected booleans, got dtype {b.dtype}")
        b = b.astype(np.bool_)
    Q, squeeze = _wrench_rows(wrenches, k)
    given = {
        "min_normal_force": min_normal_force,
        "max_normal_force": max_normal_force,
        "torsional_friction": torsional_friction,
    }
    lo, hi, gamma = _contact_model(k, m, b, given)
    model = {f: (None if given[f] is None else a) for f, a in zip(given, (lo, hi, gamma))}
    capacity = v.boolean(capacity, "capacity")
    if method == "optimal":
        F, status, its, res, margins, used, tau = _solve_optimal_many(
            P, N, mu, s, b, Q, workers, options, model, lo, hi, gamma
        )
    else:
        F, status, its, res, margins, used, tau = _solve_flrs_many(
            P, N, mu, s, b, Q, workers, options, model, lo, hi, gamma
        )
    if capacity:
        shift = float(options.get("cone_shift", 0.0)) if method == "optimal" else 0.0
        cap = _capacities(P, N, mu, s, b, Q, model, shift)
    else:
        cap = np.full(Q.shape[:2], math.nan)
    out = (F, status, status == Status.CONVERGED.value, its, res, margins, used, tau, cap)
    if squeeze:
        out = tuple(a[:, 0] for a in out)
    for a in out:
        a.setflags(write=False)
    return ManyResult(*out)

"""Public entry points: :func:`solve`, :func:`solve_batch`, :func:`warmup`.

``method`` chooses the solver:

``"flrs"`` (default)
    Hunter's Fuzzy Logic Reactive System (:mod:`flrs_core.flrs`, compiled in
    :mod:`flrs_core._kernel`).  A heuristic: fast, usually converges, not the minimum
    norm, and may stop without valid forces (``Status.NOT_CONVERGED``, never a false
    ``CONVERGED``).
``"optimal"``, ``"clarabel"``
    The exact solvers of :mod:`flrs_core.exact` (imported on first use); their options
    are theirs.
``"auto"``
    FLRS with the FLRS options; if it does not converge, :func:`exact.solve_optimal`
    answers (``method`` says which solver did, ``fallbacks == 1``, the message says why).

FLRS options (seed defaults)
----------------------------
convergence_offset : float in [0, 1e50] or "auto", default 0.05 [N]
    ``"auto"``: dX from the grasp's mean friction by the law of ``flrs-study
    offset-friction`` for the rule base in use (relative to ``||Q||`` with
    ``relative_offset=True``); :func:`flrs_core.rule_bases.auto_convergence_offset`.
    dX, the convergence cone offset (section 6.1, ``del_X``).  An absolute force by
    default: the seed's 0.05 N is tuned for wrenches of about unit size.  For a small
    wrench (||Q|| of a few mN) it dominates the answer (every engaged contact is
    squeezed to about dX), for a large one it is negligible; pass a smaller offset, or
    ``relative_offset=True``.
relative_offset : bool, default False
    If True, ``convergence_offset`` is a fraction of ``||Q''||`` (the 6-vector norm of
    the wrench in the grasp's frame, :func:`flrs_core.frame.wrench_norm`: force and
    moment about the engaged contacts' centroid over the grasp's size d, so that the
    offset does not change when the origin moves, the grasp turns or the unit of length
    changes): the offset used is ``convergence_offset * ||Q''||`` [N].  FLRS is then
    scale invariant: ``solve(g, c Q)`` gives ``c`` times the forces of ``solve(g, Q)``
    (exactly for powers of two, to rounding otherwise) when ``stability_offset`` is 0.  The
    stability offset stays absolute (it comes from a disturbance bound, eq. A.6).
stability_offset : float in [0, 1e50], default 0.0 [N]
    f_c, the contact-stability cone offset (appendix A.2, ``fc_x``); see
    :func:`flrs_core.flrs.stability_offset_from_disturbance` for eq. (A.6).  The stop
    test then uses the stability cone and the convergence cone sits dX further in.
max_iterations : int >= 0, default 30
    Internal-force updates before giving up (``n_max``; the seed counts one more).
extrapolate : bool, default True
    Use the extrapolated step (6.7) once the same contact controlled three updates in a
    row from the fourth update on.
weighting : "fuzzy" (default) or "analytic"
    Sugeno inference (section 4.3) or eq. (A.7).
analytic_exponent : odd int >= 1, default 1
    n of eq. (A.7), ``w_ij = ((er_dot_ij + er_dot_ji) / 2)^n``.  Appendix A.4 asks only
    for a positive odd n; the trial branch of the seed's ``f_sol.m`` amounts to n = 1.
    1 is also what measures best (``benchmarks/analytic_exponent.py``): on the
    ``flrs-study general`` grasps it solves 76 % of the feasible instances against 69 %
    for n = 3 and 61 % for n = 5, in fewer updates, at a median norm gap of 18 % instead
    of 14 % and 13 %; all three solve every seed example.
rule_base : (7, 7) ints in 1..7 or a preset name, default ``RB_ef`` of ``main_fnl``
    ``"seed"`` (``RB_ef``) or ``"tuned"`` (``flrs-study tune``; its provenance is in
    :mod:`flrs_core.rule_bases`).  A preset also sets ``input_centers`` and
    ``output_singletons`` unless they are given.
    ``rule_base[a, b]`` (0-based) is the 1-based output set of the rule "er_dot_ij in
    input set a and er_dot_ji in input set b" for the pair i < j - the orientation of
    ``f_sol.m``'s ``RB_ef(mf_ERd(jj, l), mf_ERd(ii, k))``, ``jj = (i-1) n + j`` indexing
    ``er_dot_ij = e_ij . er_i``.  ``RB_ef`` is symmetric; a custom base need not be.
    It reaches the kernel through the float array ``fpar`` (``_kernel`` docs): entry
    ``fpar[FP_RULES + 7 a + b] = rule_base[a, b]`` as a float, with the input centres,
    singletons and areas beside it; option sets are validated and packed once and the
    packed arrays cached (``_params``).
input_centers : (7,) strictly increasing, default (-1, -0.6, -0.2, 0, 0.2, 0.6, 1)
output_singletons : (7,), default MATLAB ``cfd_wt`` (-1, -0.75, -0.35, 0, 0.35, 0.75, 1);
    the C code's set is :data:`flrs_core.flrs.OUTPUT_SINGLETONS_C`.
output_areas : (7,) > 0, default ones
apply_c_max : bool, default False
    Clip the step k to C_max (eq. 5.52) when it exceeds a positive C_max.  C_max of the
    last update is reported in ``result.c_max`` either way.
history : bool, default False
    Return the iterates in ``result.history`` (``forces``, ``errors`` (k+1, m, 3),
    ``controlling``, ``steps``, ``c_max``, ``extrapolated`` (k,), ``weights`` (k, m, m)).
    Refused (FLRSInputError naming ``history``) when those arrays would take more than
    ``_validation.HISTORY_BYTES_LIMIT`` (256 MiB, about ``8 (6 m + m^2)`` bytes per
    iteration: m = 100 allows about 3,000 iterations).
fallback_options : dict, ``"auto"`` only
    Keyword arguments for ``exact.solve_optimal`` when it is called.  Names and values
    are checked on every call, before FLRS runs (by a dry run of ``solve_optimal`` on
    the zero wrench, remembered per option set), so that a bad value raises at once
    and not the first time FLRS fails.

Degenerate cases
----------------
* Zero wrench: the pseudoinverse start is F = 0, which lies on every cone (margin 0),
  so the result is CONVERGED after 0 iterations (unless a stability offset asks for a
  margin, in which case FLRS squeezes the object to reach it).
* A wrench outside the range of ``W_e``, the grasp matrix of the contacts with
  ``s_i > 0`` (e.g. a moment about the axis of a two-contact grasp, or any wrench
  when no contact is engaged): no forces can produce it; FLRS returns
  ``Status.INFEASIBLE`` with a certificate d (``W_i^T d = 0`` for every engaged
  contact, ``d . Q > 0``).  There is one range test for every method: the exact
  solver's, in the grasp's frame (:mod:`flrs_core.frame`: moments about the engaged
  contacts' centroid, lengths in units of their size), with its rank rule and its
  projector onto the wrenches no engaged contact can make.  When more than
  ``flrs.RANGE_RTOL`` (1e-10) of the wrench lies outside the range, the kernel stops
  and the exact solver decides (:func:`_range_verdict`): INFEASIBLE with its verified
  certificate (the same standard as its own), or, when no certificate passes (the
  wrench is within rounding of the range), FLRS iterates and certifies as usual.  So
  FLRS never calls infeasible what ``optimal`` solves.  The test does not depend on
  ``s_i`` beyond ``s_i > 0``, nor on where the object origin is or on the grasp's
  size.  FLRS makes no other infeasibility claim: a wrench in the range that no
  admissible forces produce (cones too narrow) ends as ``NOT_CONVERGED``.
* The start is ``F = M Q''`` plus one step of iterative refinement
  ``F += M (Q'' - W'' F)`` in the grasp's frame
  (:func:`flrs_core.flrs.transitional_start_forces`), so that
  ``W F = Q`` holds to rounding even when ``cond(W_s) ~ 1 / min s_i`` is large; every
  later step adds internal forces only.  Disengaged contacts carry exactly zero force.

Speed
-----
Per-grasp kernel inputs are cached (keyed by the Grasp object, dropped with it); the
default options are packed once; a float64 (6,) C-contiguous wrench takes a fast path
whose finiteness check happens inside the kernel.  Numba caches the compiled kernel on
disk (``cache=True``); :func:`warmup` compiles it, or loads it from the cache, ahead of
the first real solve.  Import does not warm up (a compile takes seconds; a cache load
tens of milliseconds), a node calls :func:`warmup` at start-up.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import math
import sys
import weakref
from typing import Any, NamedTuple

import numpy as np

from . import _kernel as K
from . import _validation as v
from . import flrs as _flrs
from .errors import FLRSInputError
from .grasp import Grasp
from .result import METHOD_DTYPE, STATUS_DTYPE, BatchResult, SolveResult, Status

_F64 = np.dtype(np.float64)
_SHAPE6 = (6,)

__all__ = ["METHODS", "FLRS_OPTIONS", "solve", "solve_batch", "warmup", "BatchResult"]

METHODS = ("flrs", "optimal", "clarabel", "auto")

#: FLRS options and their seed defaults.
FLRS_OPTIONS = {
    "convergence_offset": _flrs.CONVERGENCE_OFFSET,
    "relative_offset": False,
    "stability_offset": 0.0,
    "max_iterations": _flrs.MAX_ITERATIONS,
    "extrapolate": True,
    "weighting": "fuzzy",
    "analytic_exponent": 1,
    "rule_base": _flrs.RULE_BASE,
    "input_centers": _flrs.INPUT_CENTERS,
    "output_singletons": _flrs.OUTPUT_SINGLETONS,
    "output_areas": _flrs.OUTPUT_AREAS,
    "apply_c_max": False,
    "history": False,
}
_AUTO_ONLY = ("fallback_options",)

_STATUS_OF_CODE = {
    K.CONVERGED: Status.CONVERGED,
    K.MAX_ITERATIONS: Status.NOT_CONVERGED,
    K.NO_ERROR_REDUCTION: Status.NOT_CONVERGED,
    K.NO_CONTROLLING_CONTACT: Status.NOT_CONVERGED,
    K.WRENCH_NOT_IN_RANGE: Status.INFEASIBLE,
    K.NON_FINITE: Status.FAILED,
    K.NOT_CERTIFIED: Status.NOT_CONVERGED,
}
_STATUS_LIST = [_STATUS_OF_CODE[c] for c in range(7)]


# --------------------------------------------------------------------------------------
# per-grasp cache
# --------------------------------------------------------------------------------------
class _Prepared:
    __slots__ = ("geo", "rng", "m", "dummies", "ref", "no_range")

    def __init__(self, grasp: Grasp, ref):
        m = grasp.m
        fr = grasp.frame
        # F0 = M Q'', rows of s = 0 are zero
        start = _flrs.transitional_start_map(grasp)
        geo = np.empty((m, K.GEO_E + 3 * m))  # one row per contact, see _kernel
        geo[:, K.GEO_POS : K.GEO_POS + 3] = fr.positions  # the grasp's frame
        geo[:, K.GEO_NORMAL : K.GEO_NORMAL + 3] = grasp.normals
        geo[:, K.GEO_FRAME : K.GEO_FRAME + 9] = grasp.frames.reshape(m, 9)
        geo[:, K.GEO_MU] = grasp.friction
        geo[:, K.GEO_S] = grasp.engagement
        geo[:, K.GEO_BIDIR] = grasp.bidirectional
        geo[:, K.GEO_START : K.GEO_START + 18] = start.reshape(m, 18)
        geo[:, K.GEO_E :] = grasp.internal_directions.reshape(m, 3 * m)
        geo.setflags(write=False)
        rng = np.zeros(K.RG_SIZE)
        rng[K.RG_CENTER : K.RG_CENTER + 3] = fr.center
        rng[K.RG_L] = fr.length
        rng[K.RG_LINV] = 1.0 / fr.length
        rng[K.RG_MSCALE] = fr.length / fr.size
        # the range test: the exact solver's projector, so that both make one decision
        pnull = _exact().kernel_inputs(grasp).pnull
        rng[K.RG_K] = 1.0 if np.any(pnull) else 0.0
        rng[K.RG_PNULL : K.RG_PNULL + 36] = pnull.reshape(36)
        rng.setflags(write=False)
        self.geo = geo
        self.rng = rng
        self.m = m
        self.dummies = (
            np.zeros((1, m, 3)),
            np.zeros((1, m, 3)),
            np.zeros((1, m, m)),
            np.zeros((1, 4)),
        )
        self.ref = ref
        self.no_range: dict[bytes, Any] = {}  # ipar (by bytes) -> the same with the range test off


_PREPARED: dict = {}


def _prepared(grasp) -> _Prepared:
    p = _PREPARED.get(id(grasp))
    if p is not None and p.ref() is grasp:
        return p
    if not isinstance(grasp, Grasp):
        raise FLRSInputError("grasp", f"expected a flrs_core.Grasp, got {type(grasp).__name__}")
    key = id(grasp)
    ref = weakref.ref(grasp, functools.partial(_drop, key))
    p = _Prepared(grasp, ref)
    _PREPARED[key] = p
    return p


def _drop(key, r):
    p = _PREPARED.get(key)
    if p is not None and p.ref is r:
        del _PREPARED[key]


# --------------------------------------------------------------------------------------
# options
# --------------------------------------------------------------------------------------
class _Params(NamedTuple):
    fpar: np.ndarray
    ipar: np.ndarray
    history: bool
    max_iterations: int


def _pack(opts) -> _Params:
    fpar = np.empty(K.FP_SIZE)
    fpar[K.FP_DX] = opts["convergence_offset"]
    fpar[K.FP_FC] = opts["stability_offset"]
    fpar[K.FP_CENTERS : K.FP_CENTERS + 7] = opts["input_centers"]
    fpar[K.FP_SINGLETONS : K.FP_SINGLETONS + 7] = opts["output_singletons"]
    fpar[K.FP_AREAS : K.FP_AREAS + 7] = opts["output_areas"]
    fpar[K.FP_RULES : K.FP_RULES + 49] = np.asarray(opts["rule_base"], dtype=np.float64).reshape(49)
    ipar = np.zeros(K.IP_SIZE, dtype=np.int64)  # every slot defined, even a new one
    ipar[K.IP_MAXIT] = opts["max_iterations"]
    ipar[K.IP_EXTRAP] = int(opts["extrapolate"])
    ipar[K.IP_WEIGHTING] = 0 if opts["weighting"] == "fuzzy" else 1
    ipar[K.IP_EXPONENT] = opts["analytic_exponent"]
    ipar[K.IP_CMAX] = int(opts["apply_c_max"])
    ipar[K.IP_HISTORY] = int(opts["history"])
    ipar[K.IP_RELATIVE] = int(opts["relative_offset"])
    ipar[K.IP_NO_RANGE] = 0  # the range test on (see _without_range_test)
    fpar.setflags(write=False)
    ipar.setflags(write=False)
    return _Params(fpar, ipar, bool(opts["history"]), int(opts["max_iterations"]))


def _validate_flrs_options(options: dict, allowed_extra=()) -> dict:
    opts = dict(FLRS_OPTIONS)
    preset = options.get("rule_base")
    if isinstance(preset, str):  # a named preset (rule_bases): its sets unless given explicitly
        from .rule_bases import preset as _preset

        p = _preset(preset)
        options = {
            "input_centers": p.input_centers,
            "output_singletons": p.output_singletons,
            **options,
            "rule_base": p.rule_base,
        }
    for name, value in options.items():
        if name not in FLRS_OPTIONS:
            if name in allowed_extra:
                continue
            valid = ", ".join(list(FLRS_OPTIONS) + list(allowed_extra))
            raise FLRSInputError(name, f"unknown option for method 'flrs'; valid options: {valid}")
        if name == "convergence_offset" and isinstance(value, str):
            raise FLRSInputError(name, f"expected a float >= 0 or 'auto', got {value!r}")
        if name in ("convergence_offset", "stability_offset"):
            value = v.real_scalar(value, name, low=0.0, high=v.MAGNITUDE_LIMIT)
        elif name == "max_iterations":
            value = v.integer(value, name, low=0, high=1_000_000)
        elif name in ("extrapolate", "apply_c_max", "history", "relative_offset"):
            value = v.boolean(value, name)
        elif name == "weighting":
            if not isinstance(value, str) or value not in ("fuzzy", "analytic"):
                raise FLRSInputError(name, f"expected 'fuzzy' or 'analytic', got {value!r}")
        elif name == "analytic_exponent":
            value = v.integer(value, name, low=1, high=99)
            if value % 2 == 0:
                raise FLRSInputError(name, f"must be a positive odd integer (eq. A.7), got {value}")
        elif name == "rule_base":
            arr = v.real_array(value, name, shape=(7, 7))
            if np.any(arr != np.round(arr)) or np.any((arr < 1) | (arr > 7)):
                raise FLRSInputError(name, "expected integers 1..7 (output set numbers)")
            value = arr.astype(np.int64)
        elif name == "input_centers":
            arr = v.real_array(value, name, shape=(7,))
            if np.any(np.diff(arr) <= 0.0):
                raise FLRSInputError(name, f"must be strictly increasing, got {arr}")
            value = arr
        elif name == "output_singletons":
            value = v.real_array(value, name, shape=(7,))
        elif name == "output_areas":
            arr = v.real_array(value, name, shape=(7,))
            if np.any(arr <= 0.0):
                raise FLRSInputError(name, f"must be > 0, got {arr}")
            value = arr
        opts[name] = value
    return opts


_DEFAULT_PARAMS = _pack(FLRS_OPTIONS)
_PARAMS_CACHE: dict = {}
_PARAMS_CACHE_SIZE = 64


def _params(options: dict) -> _Params:
    if not options:
        return _DEFAULT_PARAMS
    try:
        key = tuple(sorted((k, type(x), x) for k, x in options.items()))
        hash(key)
    except TypeError:
        key = None
    if key is not None:
        p = _PARAMS_CACHE.get(key)
        if p is not None:
            return p
    p = _pack(_validate_flrs_options(options))
    if key is not None:
        if len(_PARAMS_CACHE) >= _PARAMS_CACHE_SIZE:
            _PARAMS_CACHE.clear()
        _PARAMS_CACHE[key] = p
    return p


# --------------------------------------------------------------------------------------
# wrench
# --------------------------------------------------------------------------------------
def _wrench(wrench) -> np.ndarray:
    if (
        type(wrench) is np.ndarray
        and (wrench.dtype is _F64 or wrench.dtype == _F64)
        and wrench.shape == _SHAPE6
        and wrench.flags.c_contiguous
        and wrench.flags.writeable
    ):
        return wrench  # finiteness and magnitude are checked by the kernel
    return v.real_array(wrench, "wrench", shape=(6,), limit=v.MAGNITUDE_LIMIT)


def _wrenches(wrenches) -> np.ndarray:
    arr = v.real_array(wrenches, "wrenches", ndim=2, limit=v.MAGNITUDE_LIMIT)
    if arr.shape[1] != 6:
        raise FLRSInputError("wrenches", f"expected shape (k, 6), got {arr.shape}")
    return np.ascontiguousarray(arr)


def _bad_wrench(Q, name="wrench"):
    bad = np.argwhere(~np.isfinite(Q))
    if bad.size:
        return FLRSInputError(
            name, f"must be finite; non-finite value at index {tuple(int(b) for b in bad[0])}"
        )
    try:
        v.check_limit(Q, name)
    except FLRSInputError as exc:
        return exc
    return FLRSInputError(name, "rejected by the solver kernel")  # pragma: no cover


def _good_wrench(Q) -> bool:
    return bool(np.all(np.abs(Q) <= v.MAGNITUDE_LIMIT))  # False for NaN too


# --------------------------------------------------------------------------------------
# messages
# --------------------------------------------------------------------------------------
def _message(code: int, it: int, margins: np.ndarray, residual: float, outside: float = 0.0) -> str:
    if code == K.CONVERGED:
        return f"converged after {it} iterations"
    worst = int(np.argmin(margins))
    if code == K.MAX_ITERATIONS:
        return (
            f"not converged: iteration limit ({it}) reached; contact {worst} outside its "
            f"cone by {-margins[worst]:.3g} N"
            if margins[worst] < 0
            else f"not converged: iteration limit ({it}) reached before the stop test passed"
        )
    if code == K.NO_ERROR_REDUCTION:
        return (
            f"not converged: stalled at iteration {it}, no internal force can reduce any contact "
            f"error (all er_dot are zero)"
        )
    if code == K.NO_CONTROLLING_CONTACT:
        return (
            f"not converged: stalled at iteration {it}, no contact's error is reduced by the "
            f"internal force increment (no positive dF . error)"
        )
    if code == K.WRENCH_NOT_IN_RANGE:
        return (
            f"infeasible: the wrench is outside the range of the engaged contacts' grasp "
            f"matrix ({outside:.3g} of it, normalized); no contact forces can produce it"
        )
    if code == K.NON_FINITE:
        return f"failed: the FLRS iteration overflowed at iteration {it}"
    return (
        f"not converged: stop test passed after {it} iterations but the forces fail the "
        f"certification (residual {residual:.3g}, worst margin {margins[worst]:.3g} N)"
    )


def _readonly(a):
    a.setflags(write=False)
    return a


def _range_verdict(grasp, Q):
    """The one feasibility decision for a wrench the FLRS kernel found outside the range
    of the engaged contacts' grasp matrix: the exact solver's, on the same range test
    (its projector, in the grasp's frame) and the same certificate standard
    (:func:`flrs_core.exact.certificate_quality`).  Returns its certificate (6,) when it
    proves the wrench infeasible, else None (the wrench is within rounding of the range,
    or no certificate passes: FLRS then iterates and certifies as usual, and never calls
    infeasible what the exact solver solves)."""
    r = _exact().solve_optimal(grasp, Q)
    return r.certificate if r.status is Status.INFEASIBLE else None


def _without_range_test(prep, params: _Params) -> _Params:
    key = params.ipar.tobytes()
    p = prep.no_range.get(key)
    if p is None:
        ipar = params.ipar.copy()
        ipar[K.IP_NO_RANGE] = 1
        ipar.setflags(write=False)
        p = prep.no_range[key] = params._replace(ipar=ipar)
    return p


# --------------------------------------------------------------------------------------
# FLRS
# --------------------------------------------------------------------------------------
def _history_bytes(n: int, m: int) -> int:
    """Memory [bytes] of the history arrays of n iterations at m contacts."""
    return 8 * (2 * (n + 1) * m * 3 + max(n, 1) * (m * m + 4))


def _refuse_model(grasp) -> None:
    """FLRS (seed chapters IV-VI) knows point contacts with unbounded normal force only."""
    what = []
    if grasp.has_soft_contacts:
        what.append("soft-finger contacts (torsional_friction > 0)")
    if grasp.has_force_bounds:
        what.append("normal force bounds (min_normal_force / max_normal_force)")
    raise FLRSInputError(
        "grasp",
        f"method 'flrs' does not handle {' or '.join(what)}; use method='auto' or an exact "
        "method ('optimal', 'clarabel'), which solve the full contact model",
    )


def _model_fallback_options(options: dict) -> dict:
    """``solve(..., method="auto")`` on a grasp with bounds or soft fingers: FLRS does not
    apply, so the exact solver answers with ``fallback_options`` (checked as for
    :func:`flrs_core.exact.solve_optimal`); FLRS's own options are checked and unused."""
    opts = dict(options)
    fb = opts.pop("fallback_options", None) or {}
    if not isinstance(fb, dict):
        raise FLRSInputError(
            "fallback_options", f"expected a dict of options for the exact solver, got {fb!r}"
        )
    bad = [k for k in opts if k not in FLRS_OPTIONS]
    if bad:
        raise FLRSInputError(str(bad[0]), f"unknown option {bad[0]!r} for method 'auto'")
    _check_exact_options(_exact().solve_optimal, fb, "optimal", "fallback_options")
    return fb


#: Why ``auto`` did not run FLRS on a grasp with the contact model (message prefix).
_MODEL_SKIP = "FLRS skipped: the grasp has bounds or soft fingers"


def _solve_model(grasp, wrench, options: dict) -> SolveResult:
    """``solve(..., method="auto")`` on a grasp with bounds or soft fingers: straight to the
    exact solver of the full model, :func:`flrs_core.exact.solve_optimal` (the dual
    Newton kernel; Clarabel only as its fallback), saying so in ``message``."""
    fb = _model_fallback_options(options)
    r = _exact().solve_optimal(grasp, wrench, **fb)
    return r._replace(requested_method="auto", message=f"{_MODEL_SKIP}; {r.message}")


def _with_capacity(grasp, wrench, method, options: dict) -> SolveResult:
    """``solve(..., capacity=True)``: the solve, and :func:`flrs_core.wrench_capacity` of
    its wrench (for the exact methods with their ``cone_shift``; FLRS: the true cones)."""
    opts = dict(options)
    want = v.boolean(opts.pop("capacity"), "capacity")
    r = solve(grasp, wrench, method, **opts)
    if not want:
        return r
    from .model import wrench_capacity

    shift = opts.get("cone_shift", 0.0) if method in ("optimal", "clarabel") else 0.0
    return r._replace(capacity=wrench_capacity(grasp, wrench, cone_shift=shift))


def _solve_flrs(grasp, Q, params: _Params, requested: str) -> SolveResult:
    prep = _prepared(grasp)
    if grasp._bounded or grasp._soft:
        _refuse_model(grasp)
    if params.history:
        n = params.max_iterations
        m = prep.m
        need = _history_bytes(n, m)
        if need > v.HISTORY_BYTES_LIMIT:
            raise FLRSInputError(
                "history",
                f"history=True with max_iterations={n} at {m} contacts needs "
                f"{need / 2**20:.1f} MiB, more than the {v.HISTORY_BYTES_LIMIT / 2**20:.0f} MiB "
                f"limit; lower max_iterations or drop history",
            )
        hF = np.zeros((n + 1, m, 3))
        hE = np.zeros((n + 1, m, 3))
        hW = np.zeros((max(n, 1), m, m))
        hS = np.zeros((max(n, 1), 4))
    else:
        hF, hE, hW, hS = prep.dummies
    F, margin, info = K.flrs_solve(Q, prep.geo, prep.rng, params.fpar, params.ipar, hF, hE, hW, hS)
    code = int(info[0])
    if code == K.BAD_WRENCH:
        raise _bad_wrench(Q)
    cert = None
    if code == K.WRENCH_NOT_IN_RANGE:
        cert = _range_verdict(grasp, Q)
        if cert is None:  # not proved infeasible: iterate after all
            params = _without_range_test(prep, params)
            F, margin, info = K.flrs_solve(
                Q, prep.geo, prep.rng, params.fpar, params.ipar, hF, hE, hW, hS
            )
            code = int(info[0])
    it = int(info[1])
    residual = float(info[2])
    cmax = float(info[3])
    history = None
    if params.history:
        history = {
            "forces": _readonly(hF[: it + 1].copy()),
            "errors": _readonly(hE[: it + 1].copy()),
            "controlling": _readonly(hS[:it, K.HS_L].astype(np.int64)),
            "steps": _readonly(hS[:it, K.HS_K].copy()),
            "c_max": _readonly(hS[:it, K.HS_CMAX].copy()),
            "extrapolated": _readonly(hS[:it, K.HS_EXTRAP] != 0.0),
            "weights": _readonly(hW[:it].copy()),
        }
    F.setflags(write=False)
    margin.setflags(write=False)
    if code == K.CONVERGED:
        msg = f"converged after {it} iterations"
    else:
        msg = _message(code, it, margin, residual, float(info[5]))
    return SolveResult(
        F,
        _STATUS_LIST[code],
        msg,
        "flrs",
        it,
        residual,
        margin,
        requested,
        cert if code == K.WRENCH_NOT_IN_RANGE else None,
        None if cmax != cmax else cmax,
        0,
        history,
    )


def _exact():
    mod = sys.modules.get("flrs_core.exact")  # (a dict lookup; importlib costs ~0.5 us)
    if mod is not None:
        return mod
    try:
        mod = importlib.import_module("flrs_core.exact")
    except ModuleNotFoundError as exc:  # pragma: no cover - depends on the other module
        if exc.name != "flrs_core.exact":
            raise
        raise NotImplementedError(
            "flrs_core.exact is not available; methods 'optimal', 'clarabel' "
            "and the 'auto' fallback need it"
        ) from None
    return mod


_KEYWORDS: dict = {}


def _check_exact_options(fn, options, method, argument=None):
    """Refuse option names that the exact solver ``fn`` does not take (instead of the
    ``TypeError`` Python would raise inside the call).  Values are checked by ``fn``."""
    if fn not in _KEYWORDS:
        params = inspect.signature(fn).parameters.values()
        if any(p.kind is p.VAR_KEYWORD for p in params):
            _KEYWORDS[fn] = None  # takes anything: it checks its own options
        else:
            _KEYWORDS[fn] = tuple(p.name for p in params if p.kind is p.KEYWORD_ONLY)
    names = _KEYWORDS[fn]
    if names is None:
        return
    for name in options:
        if not isinstance(name, str) or name not in names:
            raise FLRSInputError(
                argument or str(name),
                f"unknown option {name!r} for method {method!r}; valid options: {', '.join(names)}",
            )


def _check_method(method):
    if not isinstance(method, str) or method not in METHODS:
        raise FLRSInputError(
            "method", f"unknown method {method!r}; valid methods: {', '.join(METHODS)}"
        )


def _fallback(grasp, Q, flrs_result: SolveResult, fallback_options: dict) -> SolveResult:
    exact = _exact()
    r = exact.solve_optimal(grasp, Q, **fallback_options)
    why = flrs_result.message
    return r._replace(
        requested_method="auto",
        fallbacks=1,
        message=f"FLRS {why}; answered by {r.method}: {r.message}",
    )


_FALLBACK_CHECKED: dict = {}
_FALLBACK_CHECKED_SIZE = 256
_ZERO_WRENCH = np.zeros(6)
_ZERO_WRENCH.setflags(write=False)


def _frozen(name, value):
    """A hashable stand-in for one fallback option value (None: not cacheable)."""
    if value is None or type(value) in (bool, int, float, str):
        return (name, type(value), value)
    if name == "warm_start" and isinstance(value, SolveResult):
        value = value.dual  # a previous result: its dual is the start
        if value is None:
            return (name, "result without a dual")
    if type(value) is np.ndarray:  # (subclasses, masked arrays: validated every time)
        if (
            name == "warm_start"
            and value.dtype == _F64
            and value.shape == _SHAPE6
            and all(map(math.isfinite, value.tolist()))
        ):
            return (name, "finite (6,) dual")  # a new dual every tick: do not key on it
        return (name, value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, np.generic):
        return (name, type(value), value.item())
    return None


def _check_fallback_values(grasp, fb: dict) -> None:
    """Validate the VALUES of ``fallback_options`` now, not when FLRS first fails.

    The exact solver checks its own options; we let it, once, on a dry run with the
    zero wrench (a few microseconds) and remember the option set that passed, keyed by
    the solver function, the number of contacts (``weights`` is (m,)) and the option values (arrays
    by their bytes; a finite float64 (6,) ``warm_start``, new every control tick, only by its
    type).  A bad value raises FLRSInputError from this call.
    """
    fn = _exact().solve_optimal
    parts = []
    key: tuple | None = None  # None: a value that cannot be frozen, checked every time
    for name in sorted(fb):
        f = _frozen(name, fb[name])
        if f is None:
            break
        parts.append(f)
    else:
        key = (fn, grasp.m, tuple(parts))
    if key is not None and key in _FALLBACK_CHECKED:
        return
    fn(grasp, _ZERO_WRENCH, **fb)
    if key is not None:
        if len(_FALLBACK_CHECKED) >= _FALLBACK_CHECKED_SIZE:
            _FALLBACK_CHECKED.clear()
        _FALLBACK_CHECKED[key] = True


def _split_auto(grasp, options):
    fb = options.get("fallback_options", None)
    flrs_opts = {k: x for k, x in options.items() if k != "fallback_options"}
    if fb is None:
        fb = {}
    elif not isinstance(fb, dict):
        raise FLRSInputError(
            "fallback_options", f"expected a dict of options for exact.solve_optimal, got {fb!r}"
        )
    elif fb:
        _check_exact_options(_exact().solve_optimal, fb, "optimal", "fallback_options")
        if not isinstance(grasp, Grasp):
            raise FLRSInputError("grasp", f"expected a flrs_core.Grasp, got {type(grasp).__name__}")
        _check_fallback_values(grasp, fb)
    return flrs_opts, fb


def _auto_offset(grasp, options: dict) -> dict:
    """``convergence_offset="auto"``: dX from the grasp's friction by the law fitted in
    ``flrs-study offset-friction`` (:func:`flrs_core.rule_bases.auto_convergence_offset`)."""
    if options["convergence_offset"] != "auto":
        raise FLRSInputError(
            "convergence_offset",
            f"expected a float >= 0 or 'auto', got {options['convergence_offset']!r}",
        )
    if not isinstance(grasp, Grasp):
        raise FLRSInputError("grasp", f"expected a flrs_core.Grasp, got {type(grasp).__name__}")
    from .rule_bases import auto_convergence_offset

    relative = v.boolean(options.get("relative_offset", False), "relative_offset")
    dx = auto_convergence_offset(grasp, options.get("rule_base", "seed"), relative)
    return {**options, "convergence_offset": dx}


def solve(grasp, wrench, method="flrs", **options) -> SolveResult:
    """Contact forces for ``grasp`` that produce ``wrench``.

    Parameters
    ----------
    grasp : Grasp
    wrench : (6,) array_like, ``(force [N], moment [N m])`` at the object origin,
        components finite and of magnitude <= 1e50 (``_validation.MAGNITUDE_LIMIT``).
    method : one of :data:`METHODS`, default ``"flrs"``.
    **options : see the module docstring (FLRS options) or :mod:`flrs_core.exact`.

    Returns
    -------
    SolveResult; ``converged`` only if ``||W F - Q|| <= 1e-9 max(||F||, ||Q||)`` (relative
    to the larger of the force and wrench norms, not to ``||Q||`` alone: a hard squeeze
    with ``||F|| >> ||Q||`` may leave a residual above 1e-9 ``||Q||``), every engaged
    cone holds to ``1e-9 max(||F||, ||Q||)`` and disengaged contacts carry no force -
    the :func:`flrs_core.result.certify` criteria, evaluated in the kernel.

    Raises
    ------
    FLRSInputError naming the bad argument (wrench, method, an option).

    Examples
    --------
    >>> import flrs_core
    >>> g = flrs_core.Grasp([[1, 0, 0], [-1, 0, 0]], [[-1, 0, 0], [1, 0, 0]], 0.4)
    >>> r = flrs_core.solve(g, [1, 1, 0, 0, 0, 0])
    >>> r.iterations, r.forces.round(3).ravel().tolist()
    (4, [-1.3, 0.5, 0.0, 2.3, 0.5, 0.0])
    """
    if options:
        if "capacity" in options:
            return _with_capacity(grasp, wrench, method, options)
        if type(options.get("convergence_offset")) is str:
            options = _auto_offset(grasp, options)
    if type(method) is str and method == "flrs":
        return _solve_flrs(grasp, _wrench(wrench), _params(options), "flrs")
    _check_method(method)
    if method == "auto":
        if isinstance(grasp, Grasp) and (grasp._bounded or grasp._soft):
            return _solve_model(grasp, wrench, options)
        flrs_opts, fb = _split_auto(grasp, options)
        Q = _wrench(wrench)
        r = _solve_flrs(grasp, Q, _params(flrs_opts), "auto")
        if r.status is Status.CONVERGED:
            return r
        return _fallback(grasp, Q, r, fb)
    if not isinstance(grasp, Grasp):
        raise FLRSInputError("grasp", f"expected a flrs_core.Grasp, got {type(grasp).__name__}")
    # The exact solvers check the wrench themselves (shape, finite, the 1e50 limit).
    exact = _exact()
    fn = exact.solve_optimal if method == "optimal" else exact.solve_clarabel
    if method == "optimal" and len(options) == 1 and "warm_start" in options:
        r = fn(grasp, wrench, warm_start=options["warm_start"])  # a control loop's call
    else:
        _check_exact_options(fn, options, method)
        r = fn(grasp, wrench, **options)
    return r if r.requested_method else r._replace(requested_method=method)


# --------------------------------------------------------------------------------------
# batch
# --------------------------------------------------------------------------------------
_STATUS_STRINGS = np.array([s.value for s in _STATUS_LIST], dtype=STATUS_DTYPE)


def _batch_flrs(grasp, Qs, params: _Params):
    if params.history:
        raise FLRSInputError("history", "history=True is not supported by solve_batch; use solve")
    prep = _prepared(grasp)
    hF, hE, hW, hS = prep.dummies
    Fs, margins, infos = K.flrs_batch(
        Qs, prep.geo, prep.rng, params.fpar, params.ipar, hF, hE, hW, hS
    )
    codes = infos[:, 0].astype(np.int64)
    if np.any(codes == K.BAD_WRENCH):  # pragma: no cover - _wrenches already checked
        raise _bad_wrench(Qs, "wrenches")
    its = infos[:, 1].astype(np.int64)
    messages = tuple(
        f"converged after {it} iterations" if c == 0 else _message(c, it, mg, res, out)
        for c, it, mg, res, out in zip(
            codes.tolist(), its.tolist(), margins, infos[:, 2].tolist(), infos[:, 5].tolist()
        )
    )
    return prep, Fs, codes, its, infos[:, 2].copy(), margins, messages, infos[:, 3].copy()


def _rows6(results, attribute, fill):
    """(k, 6) of each result's ``attribute`` (a (6,) array or None -> ``fill``)."""
    out = np.full((len(results), 6), fill)
    for b, r in enumerate(results):
        x = getattr(r, attribute, None)
        if x is not None:
            out[b] = x
    return _readonly(out)


def _batch_from_results(results, requested, m) -> BatchResult:
    k = len(results)
    forces = np.array([r.forces for r in results]).reshape(k, m, 3)
    return BatchResult(
        _readonly(forces),
        _readonly(np.array([r.status.value for r in results], dtype=STATUS_DTYPE)),
        _readonly(np.array([r.status is Status.CONVERGED for r in results], dtype=bool)),
        _readonly(np.array([r.iterations for r in results], dtype=np.int64)),
        _readonly(np.array([r.residual for r in results], dtype=float)),
        _readonly(np.array([r.friction_margin for r in results]).reshape(k, m)),
        _readonly(np.array([r.method for r in results], dtype=METHOD_DTYPE)),
        tuple(r.message for r in results),
        _readonly(np.array([np.nan if r.c_max is None else r.c_max for r in results], dtype=float)),
        _readonly(np.array([r.fallbacks for r in results], dtype=np.int64)),
        requested,
        _rows6(results, "certificate", 0.0),
        _rows6(results, "dual", np.nan),
        _readonly(np.array([bool(r.optimal_verified) for r in results], dtype=bool)),
        None
        if all(r.tau is None for r in results)
        else _readonly(np.array([r.torques for r in results]).reshape(k, m)),
    )


def _set_row(rows, b, r: SolveResult) -> None:
    """Write result ``r`` into row ``b`` of the batch columns ``rows``."""
    (
        Fs,
        status,
        converged,
        its,
        res,
        margins,
        methods,
        messages,
        cmax,
        fallbacks,
        certs,
        duals,
        verified,
    ) = rows
    Fs[b] = r.forces
    status[b] = r.status.value
    converged[b] = r.status is Status.CONVERGED
    its[b] = r.iterations
    res[b] = r.residual
    margins[b] = r.friction_margin
    methods[b] = r.method
    messages[b] = r.message
    cmax[b] = np.nan if r.c_max is None else r.c_max
    fallbacks[b] = r.fallbacks
    certs[b] = 0.0 if r.certificate is None else r.certificate
    duals[b] = np.nan if r.dual is None else r.dual
    verified[b] = r.optimal_verified


def _row_result(rows, b, requested) -> SolveResult:
    """Row ``b`` of the batch columns as the SolveResult solve returns (FLRS rows)."""
    Fs, status, converged, its, res, margins, methods, messages, cmax, fallbacks = rows[:10]
    return SolveResult(
        Fs[b],
        Status(str(status[b])),
        messages[b],
        str(methods[b]),
        int(its[b]),
        float(res[b]),
        margins[b],
        requested,
        None,
        None if cmax[b] != cmax[b] else float(cmax[b]),
        int(fallbacks[b]),
    )


def solve_batch(grasp, wrenches, method="flrs", **options) -> BatchResult:
    """Solve for k wrenches (k, 6); row b equals ``solve(grasp, wrenches[b], method, ...)``.

    For ``"flrs"`` (and the FLRS part of ``"auto"``) one compiled call runs the same
    kernel as :func:`solve` over all rows.  ``history`` is refused.

    Returns
    -------
    BatchResult
    """
    _check_method(method)
    Qs = _wrenches(wrenches)
    if not isinstance(grasp, Grasp):
        raise FLRSInputError("grasp", f"expected a flrs_core.Grasp, got {type(grasp).__name__}")
    if options and type(options.get("convergence_offset")) is str:
        options = _auto_offset(grasp, options)
    k = Qs.shape[0]
    if grasp._bounded or grasp._soft:
        if method == "flrs":
            _refuse_model(grasp)
        if method == "auto":  # the exact solver's batch, as solve does row by row
            out = _exact().solve_optimal_batch(grasp, Qs, **_model_fallback_options(options))
            return out._replace(
                requested_method="auto",
                messages=tuple(f"{_MODEL_SKIP}; {msg}" for msg in out.messages),
            )
    if method in ("flrs", "auto"):
        if method == "auto":
            flrs_opts, fb = _split_auto(grasp, options)
        else:
            flrs_opts, fb = options, None
        params = _params(flrs_opts)
        prep, Fs, codes, its, res, margins, messages, cmax = _batch_flrs(grasp, Qs, params)
        methods = np.full(k, "flrs", dtype=METHOD_DTYPE)
        fallbacks = np.zeros(k, dtype=np.int64)
        status = _STATUS_STRINGS[codes]
        converged = codes == K.CONVERGED
        certs = np.zeros((k, 6))
        duals = np.full((k, 6), np.nan)
        verified = np.zeros(k, dtype=bool)
        # Rows that need more than the kernel (a range verdict, the auto fallback) are
        # finished one by one, in order, by the calls solve makes: row b is then what
        # solve(grasp, wrenches[b]) returns, call for call.
        todo = np.flatnonzero(
            (codes == K.WRENCH_NOT_IN_RANGE) | (~converged if method == "auto" else False)
        )
        if todo.size:
            messages = list(messages)
            status = status.copy()
            rows = (
                Fs,
                status,
                converged,
                its,
                res,
                margins,
                methods,
                messages,
                cmax,
                fallbacks,
                certs,
                duals,
                verified,
            )
            for b in todo.tolist():
                r = None
                if codes[b] == K.WRENCH_NOT_IN_RANGE:
                    r = _solve_flrs(grasp, Qs[b], params, method)
                    _set_row(rows, b, r)
                if method == "auto" and not converged[b]:
                    if r is None:
                        r = _row_result(rows, b, method)
                    _set_row(rows, b, _fallback(grasp, Qs[b], r, fb))
            messages = tuple(messages)
        return BatchResult(
            _readonly(Fs),
            _readonly(status),
            _readonly(converged),
            _readonly(its),
            _readonly(res),
            _readonly(margins),
            _readonly(methods),
            messages,
            _readonly(cmax),
            _readonly(fallbacks),
            method,
            _readonly(certs),
            _readonly(duals),
            _readonly(verified),
        )
    if not _good_wrench(Qs):  # pragma: no cover - _wrenches already checked
        raise _bad_wrench(Qs, "wrenches")
    exact = _exact()
    if method == "optimal" and hasattr(exact, "solve_optimal_batch"):
        _check_exact_options(exact.solve_optimal_batch, options, method)
        out = exact.solve_optimal_batch(grasp, Qs, **options)
        if isinstance(out, BatchResult):
            return out
        return _batch_from_results(list(out), method, grasp.m)
    fn = exact.solve_optimal if method == "optimal" else exact.solve_clarabel
    _check_exact_options(fn, options, method)
    return _batch_from_results([fn(grasp, Qs[b], **options) for b in range(k)], method, grasp.m)


def warmup(progress=None) -> float:
    """Compile (first run of this source version) or load from the disk cache every kernel
    a solve can reach: FLRS, the exact solver's and the grasp preparation's.

    ``progress``, if given, is called with one line of text before the work starts.
    Returns the time taken [s].  Call it once at start-up, before the control loop: a
    first compile takes about a minute on two cores (longer on a busy machine), a later
    process loads the cached machine code in about a second.  The cache folder is
    :func:`flrs_core.kernel_cache_dir`; ``python -m flrs_core.compile`` fills it ahead
    of time.  After this returns, no call of the public API compiles or loads a kernel,
    whatever the layout of its array arguments (read-only, strided, float32, int).
    """
    import time

    from . import _numba_cache

    if progress is not None:
        where = _numba_cache.cache_dir()
        if _numba_cache.cached_index_count() == 0:
            progress(
                f"compiling the numba kernels into {where} (the first start of this "
                "version: about a minute on two cores, longer when they are busy)"
            )
        else:
            progress(f"loading the compiled numba kernels from {where}")
    t0 = time.perf_counter()
    # Every kernel signature a public call can reach (tests/core/test_warmup.py checks
    # that none is added later): a Grasp from lists and from float64 arrays, each solver
    # with and without its options that change the kernel's argument types.
    positions = [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]]
    normals = [[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0]]
    Grasp(positions, normals, 0.4)
    g = Grasp(np.array(positions), np.array(normals), np.array([0.4, 0.4, 0.4]))
    Q = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    solve(g, Q)
    solve(g, Q, history=True)
    solve_batch(g, Q[None, :])
    r = solve(g, Q, method="optimal")
    solve(g, Q, method="optimal", warm_start=r)
    solve(g, Q, method="optimal", weights=[1.0, 2.0, 3.0])
    solve_batch(g, Q[None, :], method="optimal")
    # the grasp's frame (flrs_core.frame), used by certify, the range verdict and Clarabel
    from . import frame as _frame
    from .result import certify

    certify(g, Q, r.forces)
    _frame.dual_to_frame(g.frame, _frame.dual_from_frame(g.frame, Q))
    # solve_many's compiled loops (flrs_core.many), an infeasible row included
    from .many import solve_many

    P = np.array([positions])
    solve_many(P, np.array([normals]), 0.4, np.array([[[0.0, 0, 0, 0, 0, 1.0], Q]]))
    solve_many(P, np.array([normals]), 0.4, Q, weights=1.0)
    return time.perf_counter() - t0

"""FLRS as a call: options checked and packed, per-grasp kernel inputs, one kernel call
(:mod:`flrs_core._flrs_kernel`) per wrench or batch, its output made a result.

Used by :class:`flrs_core.solver.Solver`; the options are those of
:data:`FLRS_OPTIONS` (documented at :func:`flrs_core.solve`).  The range test, the
start and the certification follow :mod:`flrs_core.flrs` (seed chapters IV-VI,
appendix A); ``docs/design.md`` ("One Solver object") says what is cached where.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any, NamedTuple

import numpy as np

from . import _flrs_kernel as K
from . import _validation as v
from . import flrs as _flrs
from ._grasp_cache import grasp_cache
from .errors import FLRSInputError
from .grasp import Grasp
from .result import STATUS_DTYPE, SolveResult, Status

_F64 = np.dtype(np.float64)
_SHAPE6 = (6,)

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
    __slots__ = ("geo", "rng", "m", "dummies", "no_range", "bounded")

    def __init__(self, grasp: Grasp):
        m = grasp.m
        # geo and rng in one compiled call (frames, start map, range projector, e_ij)
        geo, rng = K.flrs_tables(*_table_inputs(grasp))
        geo.setflags(write=False)
        rng.setflags(write=False)
        self.geo = geo
        self.rng = rng
        self.m = m
        self.dummies = _dummies(m)
        self.no_range: dict[bytes, Any] = {}  # ipar (by bytes) -> the same with the range test off
        self.bounded = grasp.has_force_bounds  # (messages name the bounds beside the cone)

    @classmethod
    def of(cls, grasp: Grasp, geo, rng, dummies) -> _Prepared:
        """The inputs of ``grasp`` from its tables ``geo``, ``rng`` made elsewhere
        (:func:`_flrs_kernel.flrs_new_grasp`), as ``_Prepared(grasp)`` would hold them."""
        geo.setflags(write=False)
        rng.setflags(write=False)
        self = cls.__new__(cls)
        self.geo = geo
        self.rng = rng
        self.m = grasp.m
        self.dummies = dummies
        self.no_range = {}
        self.bounded = grasp.has_force_bounds
        return self


_UNBOUNDED: dict[int, tuple[np.ndarray, np.ndarray]] = {}
_DUMMIES: dict[int, tuple] = {}


def _bounds(grasp: Grasp):
    """``(lo, hi)`` (m,) of ``grasp`` (:func:`flrs_core.flrs.normal_bounds`) as read-only
    C-contiguous float64, the one array type :func:`_flrs_kernel.flrs_tables` is compiled
    for (:func:`flrs_core.warmup`)."""
    m = grasp.m
    if not grasp.has_force_bounds:
        b = _UNBOUNDED.get(m)
        if b is None:
            b = _UNBOUNDED[m] = (_readonly(np.zeros(m)), _readonly(np.full(m, np.inf)))
        return b
    return tuple(_readonly(np.array(x, dtype=np.float64)) for x in _flrs.normal_bounds(grasp))


def _table_inputs(grasp: Grasp) -> tuple:
    """The arguments of :func:`_flrs_kernel.flrs_tables` for ``grasp``: positions,
    normals, friction, engagement, bidirectional (m, 3 / m,), the normal force bounds
    ``lo``, ``hi`` (m,) of :func:`_bounds` [N] and the grasp's size [m]."""
    lo, hi = _bounds(grasp)
    return (
        grasp.positions,
        grasp.normals,
        grasp.friction,
        grasp.engagement,
        grasp.bidirectional,
        lo,
        hi,
        grasp.scale,
    )


def _dummies(m: int) -> tuple:
    """The history arrays passed when no history is asked for (the kernel leaves them
    untouched), shared by every grasp of m contacts."""
    d = _DUMMIES.get(m)
    if d is None:
        d = _DUMMIES[m] = (
            np.zeros((1, m, 3)),
            np.zeros((1, m, 3)),
            np.zeros((1, m, m)),
            np.zeros((1, 4)),
        )
    return d


def prepared(grasp) -> _Prepared:
    """The FLRS kernel inputs of ``grasp``, built on first use and kept with the grasp
    (its ``_cache`` slot: they die with it)."""
    cache = grasp_cache(grasp)
    p = cache.get("flrs_inputs")
    if p is None:
        p = cache["flrs_inputs"] = _Prepared(grasp)
    return p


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


DEFAULT_PARAMS = _pack(FLRS_OPTIONS)


def params(options: dict) -> _Params:
    """Checked and packed FLRS ``options`` (names of :data:`FLRS_OPTIONS`)."""
    if not options:
        return DEFAULT_PARAMS
    return _pack(_validate_flrs_options(options))


# --------------------------------------------------------------------------------------
# wrench
# --------------------------------------------------------------------------------------
def checked_wrench(wrench) -> np.ndarray:
    if (
        type(wrench) is np.ndarray
        and (wrench.dtype is _F64 or wrench.dtype == _F64)
        and wrench.shape == _SHAPE6
        and wrench.flags.c_contiguous
        and wrench.flags.writeable
    ):
        return wrench  # finiteness and magnitude are checked by the kernel
    return v.real_array(wrench, "wrench", shape=(6,), limit=v.MAGNITUDE_LIMIT)


def checked_wrenches(wrenches) -> np.ndarray:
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
    r = exact_module().solve_optimal(grasp, Q)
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
#: A margin message of a grasp with normal force bounds names them (the margins of such
#: grasps are the smallest slack of cone and bounds, docs/design.md "FLRS with normal
#: force bounds").
_CONE_BY = "outside its cone by"
_BOUNDS_BY = "outside its cone or bounds by"
#: Why ``auto`` did not run FLRS on a grasp with soft fingers (message prefix).
MODEL_SKIP = "FLRS skipped: it does not handle soft fingers (torsional_friction > 0)"


def refuse_model(grasp) -> None:
    """FLRSInputError for a grasp with soft fingers: FLRS (seed chapters IV-VI) knows
    point contacts; normal force bounds it handles (docs/design.md, "FLRS with normal
    force bounds"), torsional friction not.  Names the first soft contact."""
    i = int(np.flatnonzero(np.asarray(grasp.torsional_friction) > 0.0)[0])
    raise FLRSInputError(
        "grasp",
        f"method 'flrs' does not handle soft-finger contacts (contact {i} has "
        f"torsional_friction {float(grasp.torsional_friction[i])!r} > 0); use method='auto' or an "
        "exact method ('optimal', 'clarabel'), which solve the full contact model",
    )


def _history_bytes(n: int, m: int) -> int:
    """Memory [bytes] of the history arrays of n iterations at m contacts."""
    return 8 * (2 * (n + 1) * m * 3 + max(n, 1) * (m * m + 4))


def _history_arrays(prep: _Prepared, params: _Params) -> tuple:
    """The arrays the kernel writes the history into (``params.history``; refused above
    ``HISTORY_BYTES_LIMIT``), else the shared dummies it leaves untouched."""
    if not params.history:
        return prep.dummies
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
    return (
        np.zeros((n + 1, m, 3)),
        np.zeros((n + 1, m, 3)),
        np.zeros((max(n, 1), m, m)),
        np.zeros((max(n, 1), 4)),
    )


def solve_flrs(grasp, prep: _Prepared, Q, params: _Params, requested: str) -> SolveResult:
    """One FLRS solve of the checked wrench ``Q`` (float64 (6,); its finiteness and the
    1e50 limit are checked by the kernel) on ``grasp`` with inputs ``prep``."""
    hist = _history_arrays(prep, params) if params.history else prep.dummies
    F, margin, info = K.flrs_solve(Q, prep.geo, prep.rng, params.fpar, params.ipar, *hist)
    return _result(grasp, prep, Q, params, requested, F, margin, info, hist)


def solve_flrs_new(grasp, cache: dict, Q, requested: str) -> SolveResult:
    """:func:`solve_flrs` of the checked wrench ``Q`` with the default options on a
    grasp without FLRS inputs yet (``cache``, its cache, has no ``"flrs_inputs"``): the
    inputs and the solve in one compiled call (:func:`_flrs_kernel.flrs_new_grasp`, bit
    for bit the two calls), the inputs then kept in ``cache``.  Contacts that move every
    tick (a new grasp per solve) take this path."""
    dummies = _dummies(grasp.m)
    params = DEFAULT_PARAMS
    lo, hi = _bounds(grasp)
    out = K.flrs_new_grasp(
        grasp._buf, grasp.bidirectional, lo, hi, grasp.scale, Q, params.fpar, params.ipar, *dummies
    )
    geo, rng, F, margin, info = K.new_grasp_parts(out, grasp.m)
    prep = cache["flrs_inputs"] = _Prepared.of(grasp, geo, rng, dummies)
    return _result(grasp, prep, Q, params, requested, F, margin, info, dummies)


def _result(grasp, prep, Q, params, requested, F, margin, info, hist) -> SolveResult:
    """The SolveResult of a kernel run (``F``, ``margin``, ``info`` and the history
    arrays ``hist``): a wrench outside the range gets the exact solver's verdict (and,
    not proved infeasible, the iteration without the range test), then the message."""
    code, it, residual, cmax, _, outside = info.tolist()
    if code == K.BAD_WRENCH:
        raise _bad_wrench(Q)
    cert = None
    if code == K.WRENCH_NOT_IN_RANGE:
        cert = _range_verdict(grasp, Q)
        if cert is None:  # not proved infeasible: iterate after all
            params = _without_range_test(prep, params)
            F, margin, info = K.flrs_solve(Q, prep.geo, prep.rng, params.fpar, params.ipar, *hist)
            code, it, residual, cmax, _, outside = info.tolist()
    code = int(code)
    it = int(it)
    history = None
    if params.history:
        hF, hE, hW, hS = hist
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
        msg = _message(code, it, margin, residual, outside)
        if prep.bounded:
            msg = msg.replace(_CONE_BY, _BOUNDS_BY)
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


def exact_module():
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


def auto_offset(grasp, options: dict) -> dict:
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


_STATUS_STRINGS = np.array([s.value for s in _STATUS_LIST], dtype=STATUS_DTYPE)


def batch_flrs(prep: _Prepared, Qs, params: _Params):
    """The FLRS kernel over the checked wrenches ``Qs`` (k, 6): ``(Fs, codes, its,
    residuals, margins, messages, c_max)``."""
    if params.history:
        raise FLRSInputError("history", "history=True is not supported by solve_batch; use solve")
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
    if prep.bounded:
        messages = tuple(x.replace(_CONE_BY, _BOUNDS_BY) for x in messages)
    return Fs, codes, its, infos[:, 2].copy(), margins, messages, infos[:, 3].copy()

"""One solver object per grasp: options checked once, state held, one call per wrench.

:class:`Solver` is set up once for a grasp and a method and then called for every
wrench; :func:`flrs_core.solve` and :func:`flrs_core.solve_batch` are thin wrappers over
one.  What a Solver holds, and why, is in ``docs/design.md`` ("One Solver object").
"""

from __future__ import annotations

import functools
import inspect
import math
import sys
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from . import _flrs_driver as D
from . import _flrs_kernel as K
from . import _validation as v
from ._grasp_cache import grasp_cache
from ._grasp_kernel import nearby_grasp
from .errors import FLRSInputError
from .grasp import Grasp
from .result import METHOD_DTYPE, BatchResult, SolveResult, Status

__all__ = ["METHODS", "Solver"]

METHODS = ("flrs", "optimal", "clarabel", "auto")

_CONVERGED = Status.CONVERGED
_solve_flrs = D.solve_flrs
_checked_wrench = D.checked_wrench
_ZERO_WRENCH = np.zeros(6)
_ZERO_WRENCH.setflags(write=False)
#: Most Solvers kept per grasp for :func:`flrs_core.solve` (one per method and option set).
SOLVERS_PER_GRASP = 64


class Solver:
    """Contact forces for one grasp, wrench after wrench (seed eqs. 2.13-2.32, 6.1-6.7).

    Parameters
    ----------
    grasp : Grasp
    method : one of :data:`METHODS`, default ``"auto"`` (FLRS, and the exact optimum
        whenever FLRS does not converge).
    **options : the options of ``method``, as :func:`flrs_core.solve` takes them (FLRS
        options; :func:`flrs_core.exact.solve_optimal`'s or ``solve_clarabel``'s;
        ``"auto"``: FLRS options and ``fallback_options``), checked here, once;
        ``capacity=True`` adds :func:`flrs_core.wrench_capacity` to each result of
        :meth:`solve` (refused by :meth:`solve_batch`).

    Contact model (issue #14): ``"flrs"`` refuses soft fingers (naming the contact) and
    handles normal force bounds; ``"auto"`` sends a grasp with soft fingers straight to
    :func:`flrs_core.exact.solve_optimal` (the message says "FLRS skipped"), and a
    bounded one to FLRS first, falling back to the exact solver of the whole model.

    Warm start (``"optimal"``, and ``"auto"``'s fallback): each solve starts from the
    dual multiplier of the last answer that carried one.  ``warm_start`` (for ``"auto"``
    in ``fallback_options``) sets the first start (None: cold); ``False`` makes every
    solve cold.

    Attributes
    ----------
    grasp : Grasp, method : str, options : read-only mapping of the options as given.

    Raises
    ------
    FLRSInputError naming the argument or option that is wrong.

    Examples
    --------
    >>> import flrs_core
    >>> g = flrs_core.Grasp([[1, 0, 0], [-1, 0, 0]], [[-1, 0, 0], [1, 0, 0]], 0.4)
    >>> s = flrs_core.Solver(g, "optimal")
    >>> r = s.solve([1.0, 1, 0, 0, 0, 0])
    >>> (r.forces.round(3) + 0.0).ravel().tolist()  # (+ 0.0: -0.0 prints as 0.0)
    [-1.25, 0.5, 0.0, 2.25, 0.5, 0.0]
    """

    __slots__ = (
        "_grasp",
        "_target",
        "_method",
        "_options",
        "_run",
        "_batch",
        "_params",
        "_prep",
        "_mod",
        "_fn",
        "_kw",
        "_warm",
        "_follow",
        "_grasp_free",
        "_inner",
        "_shift",
    )
    _grasp: Grasp
    _target: Grasp
    _method: str
    _options: Mapping[str, Any]
    _params: Any
    _prep: Any
    _mod: Any
    _fn: Any
    _kw: dict
    _warm: Any
    _follow: bool
    _grasp_free: bool
    _inner: Any
    _shift: float

    def __init__(self, grasp, method: str = "auto", **options):
        _check_method(method)
        self._method = method
        fb = options.get("fallback_options")
        if type(fb) is dict:  # (a copy: the caller's dict may change later)
            options["fallback_options"] = dict(fb)
        self._options = MappingProxyType(options)
        self._set_up(_checked_grasp(grasp), own=True)

    # -- read-only views -----------------------------------------------------------
    @property
    def grasp(self) -> Grasp:
        """The grasp solved for (replaced by :meth:`update`)."""
        return self._grasp

    @property
    def method(self) -> str:
        """The method (one of :data:`METHODS`)."""
        return self._method

    @property
    def options(self) -> Mapping[str, Any]:
        """The options as given (read-only)."""
        return self._options

    def __repr__(self) -> str:
        return f"Solver({self._grasp!r}, method={self._method!r}, {len(self._options)} options)"

    # -- solving -------------------------------------------------------------------
    def solve(self, wrench) -> SolveResult:
        """Forces for ``wrench`` (6,) = (force [N], moment [N m]) at the object origin;
        equal, bit for bit, to :func:`flrs_core.solve` with this Solver's grasp, method
        and options and, for the exact methods, ``warm_start`` the last answer's dual.
        """
        r = self._run(self, self._target, wrench, self._warm)
        if self._follow and r.dual is not None:
            self._warm = r.dual
        return r

    def solve_batch(self, wrenches) -> BatchResult:
        """Forces for k wrenches (k, 6); row b equals :meth:`solve` of ``wrenches[b]``
        on this Solver as it is before the call (every row starts from the same warm
        start).  The last row's dual, if any, becomes the next start."""
        b = self._batch(self, self._target, D.checked_wrenches(wrenches), self._warm)
        duals = b.duals
        if self._follow and duals is not None:
            ok = np.flatnonzero(np.all(np.isfinite(duals), axis=1))
            if ok.size:
                self._warm = duals[ok[-1]]
        return b

    def update(self, grasp) -> None:
        """Solve for new contacts from now on, with the same method and options.

        Afterwards the Solver equals ``Solver(grasp, method, **options)`` whose warm start
        is the current one when it still helps - same number of contacts, same
        bi-directional flags and disengaged contacts, every contact moved by at most
        ``WARM_KEEP_MOVE`` of the grasp's size and every normal turned by at most
        ``WARM_KEEP_ANGLE`` - and cold otherwise.  Options that depend on the grasp
        (``weights``, ``convergence_offset="auto"``) are checked again: on
        FLRSInputError the Solver is left as it was.
        """
        grasp = _checked_grasp(grasp)
        warm = self._warm if self._warm is not None and nearby(self._grasp, grasp) else None
        if self._grasp_free and grasp.has_soft_contacts is self._grasp.has_soft_contacts:
            # Nothing to check again: only the grasp's own inputs change.
            target = grasp._shared_copy()
            self._prep = None if self._prep is None else D.prepared(target)
            self._grasp, self._target = grasp, target
        else:
            self._set_up(grasp, own=True)
        self._warm = warm

    # -- set-up --------------------------------------------------------------------
    @classmethod
    def _shared(cls, grasp, method, options) -> Solver:
        """The Solver :func:`flrs_core.solve` keeps on ``grasp`` for one method and option
        set: it works on the grasp itself (its kernel inputs, result pages and the
        kernel's reuse record are the grasp's, as :func:`flrs_core.exact.solve_optimal`
        uses them), which each call passes (``_run(s, grasp, wrench, warm)``): it holds
        no reference to the grasp, so that the grasp's cache makes no reference cycle."""
        _check_method(method)
        s = cls.__new__(cls)
        s._method = method
        s._options = MappingProxyType(options)
        s._set_up(grasp, own=False)
        s._grasp = s._target = None  # type: ignore[assignment]
        return s

    def _set_up(self, grasp: Grasp, own: bool) -> None:
        """Check the options for ``grasp`` and hold what the solves need; assigns
        nothing before every check has passed."""
        options = dict(self._options)
        method = self._method
        capacity = "capacity" in options and v.boolean(options.pop("capacity"), "capacity")
        # A Solver of its own works on a private copy of the grasp (the same arrays): its
        # kernel inputs, result pages and reuse record are then its own.
        target = grasp._shared_copy() if own else grasp
        params = prep = mod = fn = None
        kw: dict = {}
        warm: Any = None
        run = method
        if method in ("flrs", "auto"):
            fb = options.pop("fallback_options", None) if method == "auto" else None
            if type(options.get("convergence_offset")) is str:
                options = D.auto_offset(grasp, options)
            params = D.params(options)
            if method == "auto":
                mod = D.exact_module()
                kw = _fallback_options(mod, target, fb)
            if grasp.has_soft_contacts:  # FLRS knows point contacts (and normal force bounds)
                if method == "flrs":
                    D.refuse_model(grasp)
                run = "auto-model"  # the exact solver of the whole model, straight away
            else:
                prep = D.prepared(target)
        else:
            mod = D.exact_module()
            fn = mod.solve_optimal if method == "optimal" else mod.solve_clarabel
            _check_exact_options(fn, options, method)
            check = getattr(mod, "check_options", None)  # (values: once, here)
            if options and check is not None:
                check(target, **options)
            kw = {k: x for k, x in options.items() if k != "warm_start" or method != "optimal"}
        if method == "optimal":
            warm = self._options.get("warm_start")
        elif method == "auto":
            warm = kw.pop("warm_start", None)
        self._grasp, self._target = grasp, target
        self._params, self._prep = params, prep  # (FLRS)
        self._mod, self._fn, self._kw = mod, fn, kw  # (the exact solver's)
        self._follow = warm is not False and method in ("optimal", "auto")
        # No option is checked against the grasp (update then only swaps the grasp).
        self._grasp_free = set(self._options) <= {"capacity", "warm_start"}
        self._warm = None if warm is False or warm is True else warm
        self._run, self._batch = _RUNS[run]
        self._inner = None
        self._shift = 0.0
        if capacity:  # (a wrapper: solves without capacity pay nothing for it)
            self._inner = self._run
            self._shift = float(options.get("cone_shift", 0.0)) if fn is not None else 0.0
            self._run = Solver._solve_capacity
            self._batch = Solver._batch_capacity

    # -- one solve per method (``warm``: the exact solver's start, None for cold) ------
    def _solve_flrs(self, target, wrench, warm) -> SolveResult:
        return _solve_flrs(target, self._prep, _checked_wrench(wrench), self._params, "flrs")

    def _solve_auto(self, target, wrench, warm) -> SolveResult:
        Q = _checked_wrench(wrench)
        r = _solve_flrs(target, self._prep, Q, self._params, "auto")
        if r.status is _CONVERGED:
            return r
        return self._fallback(target, Q, r, warm)

    def _solve_optimal(self, target, wrench, warm) -> SolveResult:
        kw = self._kw
        if warm is None:
            r = self._fn(target, wrench, **kw) if kw else self._fn(target, wrench)
        elif kw:
            r = self._fn(target, wrench, warm_start=warm, **kw)
        else:
            r = self._fn(target, wrench, warm_start=warm)
        return r if r.requested_method else r._replace(requested_method="optimal")

    def _solve_clarabel(self, target, wrench, warm) -> SolveResult:
        r = self._fn(target, wrench, **self._kw)
        return r if r.requested_method else r._replace(requested_method="clarabel")

    def _solve_model(self, target, wrench, warm) -> SolveResult:
        """``"auto"`` on a grasp with soft fingers, which FLRS does not handle: straight to
        :func:`flrs_core.exact.solve_optimal` (the dual Newton kernel solves the whole
        contact model; Clarabel only as its fallback), saying so in ``message``."""
        fn = self._mod.solve_optimal
        if warm is None:
            r = fn(target, wrench, **self._kw)
        else:
            r = fn(target, wrench, warm_start=warm, **self._kw)
        return r._replace(requested_method="auto", message=f"{D.MODEL_SKIP}; {r.message}")

    def _solve_capacity(self, target, wrench, warm) -> SolveResult:
        """The solve, and :func:`flrs_core.wrench_capacity` of its wrench (``capacity=True``;
        the exact methods with their ``cone_shift``, FLRS and ``"auto"``: the true cones)."""
        from .model import wrench_capacity

        r = self._inner(self, target, wrench, warm)
        return r._replace(capacity=wrench_capacity(target, wrench, cone_shift=self._shift))

    def _fallback(self, target, Q, flrs_result: SolveResult, warm) -> SolveResult:
        """``exact.solve_optimal`` for a wrench FLRS did not solve (``"auto"``)."""
        fn = self._mod.solve_optimal
        if warm is None:
            r = fn(target, Q, **self._kw)
        else:
            r = fn(target, Q, warm_start=warm, **self._kw)
        return r._replace(
            requested_method="auto",
            fallbacks=1,
            message=f"FLRS {flrs_result.message}; answered by {r.method}: {r.message}",
        )

    # -- the default FLRS Solvers (no options; one per method serves every grasp) -----
    def _solve_flrs_any(self, target, wrench, warm) -> SolveResult:
        """``"flrs"`` without options on any grasp: its FLRS inputs from its cache, or,
        on a grasp's first solve, made with the solve in one compiled call
        (:func:`_flrs_driver.solve_flrs_new`)."""
        cache = target._cache
        prep = None if cache is None else cache.get("flrs_inputs")
        if prep is not None:  # (only made for grasps without soft fingers)
            return _solve_flrs(target, prep, _checked_wrench(wrench), D.DEFAULT_PARAMS, "flrs")
        if target.has_soft_contacts:
            D.refuse_model(target)
        if cache is None:
            cache = target._cache = {}
        cache["flrs"] = self  # (flrs_core.solve then finds it at once)
        return D.solve_flrs_new(target, cache, _checked_wrench(wrench), "flrs")

    def _solve_auto_any(self, target, wrench, warm) -> SolveResult:
        """``"auto"`` without options on any grasp: :meth:`_solve_auto` with the grasp's
        FLRS inputs as :meth:`_solve_flrs_any` finds or makes them (soft fingers:
        :meth:`_solve_model`)."""
        if target.has_soft_contacts:
            return self._solve_model(target, wrench, warm)
        Q = _checked_wrench(wrench)
        cache = target._cache
        prep = None if cache is None else cache.get("flrs_inputs")
        if prep is not None:
            r = _solve_flrs(target, prep, Q, D.DEFAULT_PARAMS, "auto")
        else:
            if cache is None:
                cache = target._cache = {}
            r = D.solve_flrs_new(target, cache, Q, "auto")
        if r.status is _CONVERGED:
            return r
        return self._fallback(target, Q, r, warm)

    def _batch_flrs_any(self, target, Qs, warm) -> BatchResult:
        """:meth:`_batch_flrs` of the default FLRS Solvers, on the grasp's own inputs."""
        if target.has_soft_contacts:
            if self._method == "flrs":
                D.refuse_model(target)
            return self._batch_model(target, Qs, warm)
        return self._batch_flrs_on(target, D.prepared(target), Qs, warm)

    # -- batches -------------------------------------------------------------------
    def _batch_flrs(self, target, Qs, warm) -> BatchResult:
        return self._batch_flrs_on(target, self._prep, Qs, warm)

    def _batch_flrs_on(self, target, prep, Qs, warm) -> BatchResult:
        """FLRS over the wrenches ``Qs`` on ``target`` with its inputs ``prep``."""
        method = self._method
        k = Qs.shape[0]
        Fs, codes, its, res, margins, messages, cmax = D.batch_flrs(prep, Qs, self._params)
        methods = np.full(k, "flrs", dtype=METHOD_DTYPE)
        fallbacks = np.zeros(k, dtype=np.int64)
        status = D._STATUS_STRINGS[codes]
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
        cols = {
            "forces": Fs,
            "status": status,
            "converged": converged,
            "iterations": its,
            "residual": res,
            "friction_margin": margins,
            "method": methods,
            "message": list(messages) if todo.size else messages,
            "c_max": cmax,
            "fallbacks": fallbacks,
            "certificate": certs,
            "dual": duals,
            "optimal_verified": verified,
        }
        if todo.size:
            cols["status"] = status = status.copy()
            for b in todo.tolist():
                r = None
                if codes[b] == K.WRENCH_NOT_IN_RANGE:
                    r = D.solve_flrs(target, prep, Qs[b], self._params, method)
                    _set_row(cols, b, r)
                if method == "auto" and not converged[b]:
                    if r is None:
                        r = _row_result(cols, b, method)
                    _set_row(cols, b, self._fallback(target, Qs[b], r, warm))
        return BatchResult(
            _readonly(Fs),
            _readonly(status),
            _readonly(converged),
            _readonly(its),
            _readonly(res),
            _readonly(margins),
            _readonly(methods),
            tuple(cols["message"]),
            _readonly(cmax),
            _readonly(fallbacks),
            method,
            _readonly(certs),
            _readonly(duals),
            _readonly(verified),
        )

    def _batch_model(self, target, Qs, warm) -> BatchResult:
        """``"auto"`` on a grasp with soft fingers: the exact solver's batch, as
        :meth:`_solve_model` row by row."""
        kw = self._kw if warm is None else dict(self._kw, warm_start=warm)
        out = self._mod.solve_optimal_batch(target, Qs, **kw)
        return out._replace(
            requested_method="auto",
            messages=tuple(f"{D.MODEL_SKIP}; {msg}" for msg in out.messages),
        )

    def _batch_capacity(self, target, Qs, warm) -> BatchResult:
        raise FLRSInputError(
            "capacity",
            "capacity=True is not supported by solve_batch (BatchResult has no "
            "capacity column); use solve, or flrs_core.wrench_capacity per wrench",
        )

    def _batch_exact(self, target, Qs, warm) -> BatchResult:
        if not D._good_wrench(Qs):  # pragma: no cover - checked_wrenches already checked
            raise D._bad_wrench(Qs, "wrenches")
        method, mod, kw = self._method, self._mod, self._kw
        if method == "optimal" and warm is not None:
            kw = dict(kw, warm_start=warm)
        if method == "optimal" and hasattr(mod, "solve_optimal_batch"):
            _check_exact_options(mod.solve_optimal_batch, kw, method)
            out = mod.solve_optimal_batch(target, Qs, **kw)
            if isinstance(out, BatchResult):
                return out
            return _batch_from_results(list(out), method, target.m)
        results = [self._fn(target, Qs[b], **kw) for b in range(Qs.shape[0])]
        return _batch_from_results(results, method, target.m)


_RUNS = {
    "flrs": (Solver._solve_flrs, Solver._batch_flrs),
    "auto": (Solver._solve_auto, Solver._batch_flrs),
    "optimal": (Solver._solve_optimal, Solver._batch_exact),
    "clarabel": (Solver._solve_clarabel, Solver._batch_exact),
    "auto-model": (Solver._solve_model, Solver._batch_model),  # "auto", soft fingers
}


# --------------------------------------------------------------------------------------
# checks
# --------------------------------------------------------------------------------------
def _checked_grasp(grasp) -> Grasp:
    if not isinstance(grasp, Grasp):
        raise FLRSInputError("grasp", f"expected a flrs_core.Grasp, got {type(grasp).__name__}")
    return grasp


def _check_method(method) -> None:
    if not isinstance(method, str) or method not in METHODS:
        raise FLRSInputError(
            "method", f"unknown method {method!r}; valid methods: {', '.join(METHODS)}"
        )


@functools.lru_cache(maxsize=16)
def _keyword_names(fn) -> tuple[str, ...] | None:
    """The keyword-only parameter names of ``fn`` (None: it takes any keyword); kept
    per function (``inspect.signature`` takes about 10 us, a Solver's set-up 2)."""
    params = inspect.signature(fn).parameters.values()
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    return tuple(p.name for p in params if p.kind is p.KEYWORD_ONLY)


def _check_exact_options(fn, options, method, argument=None) -> None:
    """Refuse option names that the exact solver ``fn`` does not take (instead of the
    ``TypeError`` Python would raise inside the call).  Values are checked by ``fn``."""
    names = _keyword_names(fn)
    if names is None:
        return
    for name in options:
        if not isinstance(name, str) or name not in names:
            raise FLRSInputError(
                argument or str(name),
                f"unknown option {name!r} for method {method!r}; valid options: {', '.join(names)}",
            )


def _fallback_options(mod, grasp, fb) -> dict:
    """``fallback_options`` of ``"auto"`` checked now, not when FLRS first fails: names
    against ``exact.solve_optimal``'s, values by ``exact.check_options`` (a module
    without it, such as a test's stand-in: by one dry run on the zero wrench)."""
    if fb is None:
        return {}
    if not isinstance(fb, dict):
        raise FLRSInputError(
            "fallback_options", f"expected a dict of options for exact.solve_optimal, got {fb!r}"
        )
    if fb:
        _check_exact_options(mod.solve_optimal, fb, "optimal", "fallback_options")
        check = getattr(mod, "check_options", None)
        if check is not None:
            check(grasp, **fb)
        else:
            start = fb.get("warm_start")
            dry = fb if type(start) is not bool else {k: x for k, x in fb.items() if x is not start}
            mod.solve_optimal(grasp, _ZERO_WRENCH, **dry)
    return dict(fb)


def nearby(a: Grasp, b: Grasp) -> bool:
    """Is grasp ``b`` grasp ``a`` with its contacts moved a little (``WARM_KEEP_*``,
    :func:`flrs_core._grasp_kernel.nearby_grasp`)?"""
    return a.m == b.m and nearby_grasp(
        a._buf, a._bidirectional, b._buf, b._bidirectional, max(a.scale, b.scale)
    )


# --------------------------------------------------------------------------------------
# the Solvers flrs_core.solve keeps per grasp
# --------------------------------------------------------------------------------------
def _frozen(name, value):
    """A hashable stand-in for one option value (None: not cacheable)."""
    if value is None or type(value) in (bool, int, float, str):
        return (name, type(value), value)
    if name == "warm_start" and isinstance(value, SolveResult):
        value = value.dual  # a previous result: its dual is the start
        if value is None:
            return (name, "result without a dual")
    if type(value) is np.ndarray:  # (subclasses, masked arrays: validated every time)
        if (
            name == "warm_start"
            and value.dtype == D._F64
            and value.shape == D._SHAPE6
            and all(map(math.isfinite, value.tolist()))
        ):
            return (name, "finite (6,) dual")  # a new dual every tick: do not key on it
        return (name, value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, np.generic):
        return (name, type(value), value.item())
    if name == "fallback_options" and type(value) is dict:
        parts = []
        for k in sorted(value, key=str):
            f = _frozen(k, value[k])
            if f is None:
                return None
            parts.append(f)
        return (name, tuple(parts))
    return None


def _key(method, options: dict):
    """The per-grasp cache key of ``(method, options)`` (None: not cacheable)."""
    parts = [method]
    for name in sorted(options, key=str):
        if method == "optimal" and name == "warm_start":
            continue  # each call's own start (solve_optimal checks it)
        f = _frozen(name, options[name])
        if f is None:
            return None
        parts.append(f)
    return tuple(parts)


#: The Solvers of ``"optimal"`` and ``"clarabel"`` without options (grasp-independent).
_EXACT_DEFAULTS: dict[str, Solver] = {}
#: The Solvers of ``"flrs"`` and ``"auto"`` without options: grasp-independent too
#: (their per-call methods take the grasp's FLRS inputs from its cache).
_FLRS_DEFAULTS: dict[str, Solver] = {}


def _flrs_default(method: str) -> Solver:
    """The Solver of ``method`` ("flrs" or "auto") without options, for every grasp: what
    :meth:`Solver._set_up` holds for no options, without a grasp's inputs (``_prep``
    None: :meth:`Solver._solve_flrs_any` reads them per call).  A new grasp then costs
    no set-up in Python, only its FLRS inputs, made with its first solve."""
    s = _FLRS_DEFAULTS.get(method)
    if s is not None and (s._mod is None or s._mod is sys.modules.get("flrs_core.exact")):
        return s
    s = Solver.__new__(Solver)
    s._method = method
    s._options = MappingProxyType({})
    s._grasp = s._target = None  # type: ignore[assignment]
    s._params = D.DEFAULT_PARAMS
    s._prep = None
    s._mod = D.exact_module() if method == "auto" else None
    s._fn = None
    s._kw = {}
    s._follow = method == "auto"
    s._warm = None
    s._inner = None
    s._shift = 0.0
    s._run = Solver._solve_flrs_any if method == "flrs" else Solver._solve_auto_any
    s._batch = Solver._batch_flrs_any
    _FLRS_DEFAULTS[method] = s
    return s


def cached_solver(grasp, method, options: dict) -> Solver:
    """The Solver :func:`flrs_core.solve` uses for ``(grasp, method, options)``, kept on
    the grasp (at most ``SOLVERS_PER_GRASP``): the options are checked once per set."""
    if type(method) is not str:
        _check_method(method)  # (before any comparison: an array's == is elementwise)
    if (not options and (method == "optimal" or method == "clarabel")) or (
        method == "optimal" and len(options) == 1 and "warm_start" in options
    ):
        # Nothing of these depends on the grasp (the exact solver keeps its tables on the
        # grasp itself): one Solver per method serves every grasp, so that contacts that
        # move every tick (a new grasp per call) set nothing up.
        s = _EXACT_DEFAULTS.get(method)
        if s is None or s._mod is not sys.modules.get("flrs_core.exact"):
            s = _EXACT_DEFAULTS[method] = Solver._shared(grasp, method, {})
        return s
    if not options and (method == "flrs" or method == "auto"):
        if not isinstance(grasp, Grasp):
            _checked_grasp(grasp)
        return _flrs_default(method)
    cache = grasp_cache(grasp)
    key = _key(method, options) if options else method
    if key is not None:
        s = cache.get(key)
        # (an exact module replaced since, e.g. by a test's stand-in: set up again)
        if s is not None and (s._mod is None or s._mod is sys.modules.get("flrs_core.exact")):
            return s
    s = Solver._shared(grasp, method, options)
    if key is not None:
        if len(cache) >= SOLVERS_PER_GRASP:
            for k in [k for k, x in cache.items() if isinstance(x, Solver)]:
                del cache[k]
        cache[key] = s
    return s


# --------------------------------------------------------------------------------------
# batch results
# --------------------------------------------------------------------------------------
def _readonly(a):
    a.setflags(write=False)
    return a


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
        _readonly(np.array([r.status.value for r in results], dtype=D.STATUS_DTYPE)),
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


def _set_row(cols: dict, b: int, r: SolveResult) -> None:
    """Write result ``r`` into row ``b`` of the batch columns ``cols`` (by field name)."""
    cols["forces"][b] = r.forces
    cols["status"][b] = r.status.value
    cols["converged"][b] = r.status is Status.CONVERGED
    cols["iterations"][b] = r.iterations
    cols["residual"][b] = r.residual
    cols["friction_margin"][b] = r.friction_margin
    cols["method"][b] = r.method
    cols["message"][b] = r.message
    cols["c_max"][b] = np.nan if r.c_max is None else r.c_max
    cols["fallbacks"][b] = r.fallbacks
    cols["certificate"][b] = 0.0 if r.certificate is None else r.certificate
    cols["dual"][b] = np.nan if r.dual is None else r.dual
    cols["optimal_verified"][b] = r.optimal_verified


def _row_result(cols: dict, b: int, requested: str) -> SolveResult:
    """Row ``b`` of the batch columns as the SolveResult solve returns (FLRS rows)."""
    cmax = cols["c_max"][b]
    return SolveResult(
        cols["forces"][b],
        Status(str(cols["status"][b])),
        cols["message"][b],
        str(cols["method"][b]),
        int(cols["iterations"][b]),
        float(cols["residual"][b]),
        cols["friction_margin"][b],
        requested,
        None,
        None if cmax != cmax else float(cmax),
        int(cols["fallbacks"][b]),
    )

"""Public entry points: :func:`solve`, :func:`solve_batch`, :func:`warmup`, thin
wrappers over :class:`flrs_core.Solver` (the same results, bit for bit).

``method`` chooses the solver:

``"flrs"`` (default)
    Hunter's Fuzzy Logic Reactive System (:mod:`flrs_core.flrs`, compiled in
    :mod:`flrs_core._flrs_kernel`): a heuristic, usually converges, not the minimum norm; it
    may end ``NOT_CONVERGED``, never a false ``CONVERGED``.
``"optimal"``, ``"clarabel"``
    The exact solvers of :mod:`flrs_core.exact`, with their options.
``"auto"``
    FLRS; when it does not converge :func:`exact.solve_optimal` answers (``method`` says
    which did, ``fallbacks == 1``, the message says why).  A grasp with soft fingers
    (``torsional_friction > 0``), which FLRS does not handle, goes straight to
    :func:`exact.solve_optimal` (the message starts "FLRS skipped"); normal force bounds
    FLRS handles, and the exact fallback solves the whole contact model.

``"flrs"`` refuses grasps with soft fingers (FLRSInputError naming the contact).
``capacity=True`` (any method, :func:`solve` only) adds
:func:`flrs_core.wrench_capacity` of the wrench as ``result.capacity`` (the exact
methods with their ``cone_shift``).

FLRS options (seed defaults)
----------------------------
convergence_offset : float in [0, 1e50] [N] or "auto", default 0.05
    dX, the convergence cone offset (section 6.1).  ``"auto"``: from the grasp's mean
    friction (:func:`flrs_core.rule_bases.auto_convergence_offset`).
relative_offset : bool, default False
    ``convergence_offset`` is then a fraction of ``||Q''||`` (the wrench in the grasp's
    frame, :func:`flrs_core.frame.wrench_norm`): FLRS becomes scale invariant.
stability_offset : float in [0, 1e50] [N], default 0.0
    f_c, the contact-stability cone offset (appendix A.2, eq. A.6).
max_iterations : int in [0, 1e6], default 30
    Internal-force updates before giving up (``n_max``; the seed counts one more).
extrapolate : bool, default True
    The extrapolated step (6.7) once one contact controlled three updates in a row.
weighting : "fuzzy" (default, section 4.3) or "analytic" (eq. A.7)
analytic_exponent : odd int in [1, 99], default 1
    n of eq. (A.7), ``w_ij = ((er_dot_ij + er_dot_ji) / 2)^n``.
rule_base : (7, 7) ints in 1..7, or "seed" / "tuned", default ``RB_ef`` of ``main_fnl``
    ``rule_base[a, b]``: the 1-based output set for er_dot_ij in input set a and
    er_dot_ji in set b (i < j).  A preset also sets the two arrays below unless given.
input_centers : (7,) strictly increasing, default (-1, -0.6, -0.2, 0, 0.2, 0.6, 1)
output_singletons : (7,), default MATLAB ``cfd_wt`` (-1, -0.75, -0.35, 0, 0.35, 0.75, 1)
output_areas : (7,) > 0, default ones
apply_c_max : bool, default False
    Clip the step to C_max (eq. 5.52); ``result.c_max`` reports it either way.
history : bool, default False
    The iterates in ``result.history`` (``forces``, ``errors`` (k+1, m, 3),
    ``controlling``, ``steps``, ``c_max``, ``extrapolated`` (k,), ``weights`` (k, m, m));
    refused beyond ``constants.HISTORY_BYTES_LIMIT`` (256 MiB).
fallback_options : dict, ``"auto"`` only
    Options of ``exact.solve_optimal``, checked before FLRS runs.

Degenerate cases: a zero wrench converges after 0 iterations (F = 0); a wrench outside
the range of the engaged contacts' grasp matrix is ``INFEASIBLE`` with a certificate when
the exact solver's range test and certificate say so (one feasibility decision for every
method); disengaged contacts carry exactly zero force.  Rationale and measurements:
``docs/design.md`` ("The FLRS call", "One Solver object").
"""

from __future__ import annotations

import numpy as np

from . import _flrs_driver as D
from .grasp import Grasp
from .result import BatchResult, SolveResult
from .solver import METHODS, Solver, _check_method, cached_solver

__all__ = ["METHODS", "FLRS_OPTIONS", "solve", "solve_batch", "warmup", "BatchResult", "Solver"]

#: FLRS options and their seed defaults.
FLRS_OPTIONS = D.FLRS_OPTIONS
# (the FLRS call's inputs, for tests that drive the kernel directly)
_prepared = D.prepared
_params = D.params
_pack = D._pack


def _exact_start(method, options):
    """The exact solver's start in ``options`` (``warm_start``; for ``"auto"`` in
    ``fallback_options``), passed per call: a Solver kept for the options serves every
    start."""
    if method == "optimal":
        return options.get("warm_start")
    if method == "auto":
        fb = options.get("fallback_options")
        if type(fb) is dict:
            return fb.get("warm_start")
    return None


def solve(grasp, wrench, method="flrs", **options) -> SolveResult:
    """Contact forces for ``grasp`` that produce ``wrench``.

    Parameters
    ----------
    grasp : Grasp
    wrench : (6,) array_like, ``(force [N], moment [N m])`` at the object origin,
        components finite and of magnitude <= 1e50 (``constants.MAGNITUDE_LIMIT``).
    method : one of :data:`METHODS`, default ``"flrs"``.
    **options : see the module docstring (FLRS options) or :mod:`flrs_core.exact`.

    Returns
    -------
    SolveResult; ``converged`` only if ``||W F - Q|| <= 1e-9 max(||F||, ||Q||)``, every
    engaged cone holds to ``1e-9 max(||F||, ||Q||)`` and disengaged contacts carry no
    force (the :func:`flrs_core.result.certify` criteria, evaluated in the kernel).

    Raises
    ------
    FLRSInputError naming the bad argument (grasp, wrench, method, an option).

    Notes
    -----
    ``Solver(grasp, method, **options).solve(wrench)``, with the Solver kept on the grasp
    per method and option set (so the options are checked once per set).

    Examples
    --------
    >>> import flrs_core
    >>> g = flrs_core.Grasp([[1, 0, 0], [-1, 0, 0]], [[-1, 0, 0], [1, 0, 0]], 0.4)
    >>> r = flrs_core.solve(g, [1, 1, 0, 0, 0, 0])
    >>> r.iterations, r.forces.round(3).ravel().tolist()
    (4, [-1.3, 0.5, 0.0, 2.3, 0.5, 0.0])
    """
    if not options:
        cache = getattr(grasp, "_cache", None)  # (the FLRS Solver kept on the grasp, at once)
        if cache is not None and type(method) is str:
            s = cache.get(method)
            if s is not None and s._mod is None:
                return s._run(s, grasp, wrench, None)
        s = cached_solver(grasp, method, options)
        return s._run(s, grasp, wrench, None)
    s = cached_solver(grasp, method, options)
    if method == "optimal":
        return s._run(s, grasp, wrench, options.get("warm_start"))
    return s._run(s, grasp, wrench, _exact_start(method, options))


def solve_batch(grasp, wrenches, method="flrs", **options) -> BatchResult:
    """Solve for k wrenches (k, 6); row b equals ``solve(grasp, wrenches[b], method, ...)``.

    For ``"flrs"`` (and the FLRS part of ``"auto"``) one compiled call runs the same
    kernel as :func:`solve` over all rows.  ``history`` is refused.

    Returns
    -------
    BatchResult
    """
    _check_method(method)
    Qs = D.checked_wrenches(wrenches)
    s = cached_solver(grasp, method, options)
    return s._batch(s, grasp, Qs, _exact_start(method, options) if options else None)


def warmup(progress=None, *, part=None) -> float:
    """Compile (first run of this source version) or load from the disk cache every kernel
    a solve can reach: FLRS, the exact solver's, the grasp preparation's and
    :func:`flrs_core.wrench_capacity`'s.

    ``progress``, if given, is called with one line of text before the work starts.
    Returns the time taken [s].  Call it once at start-up, before the control loop: a
    first compile takes four to five minutes on two cores (longer on a busy machine;
    ``python -m flrs_core.compile`` runs its two halves in two processes), a later
    process loads the cached machine code in about a second.  The cache folder is
    :func:`flrs_core.kernel_cache_dir`.  After this returns, no call of the public API
    compiles or loads a kernel, whatever the layout of its array arguments (read-only,
    strided, float32, int).  ``part`` 0 or 1: only that half of the calls (what
    ``flrs_core.compile`` gives each process).
    """
    import time

    from . import _numba_cache

    if progress is not None:
        where = _numba_cache.cache_dir()
        if _numba_cache.cached_index_count() == 0:
            progress(
                f"compiling the numba kernels into {where} (the first start of this "
                "version: four to five minutes on two cores, longer when they are busy)"
            )
        else:
            progress(f"loading the compiled numba kernels from {where}")
    t0 = time.perf_counter()
    # Every kernel signature a public call can reach (tests/core/test_kernel_cache.py
    # checks that none is added later), in two halves of about equal compile time.
    halves = (_warm_flrs, _warm_exact) if part is None else ((_warm_flrs, _warm_exact)[part],)
    for half in halves:
        half()
    return time.perf_counter() - t0


_P = [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]]
_N = [[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0]]
_Q = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0])


def _warm_flrs() -> None:
    """Warm-up, first half: a Grasp from lists and from float64 arrays, FLRS with and
    without its options that change the kernel's argument types, solve_many's FLRS loop."""
    from .many import solve_many

    Grasp(_P, _N, 0.4)
    g = Grasp(np.array(_P), np.array(_N), np.array([0.4, 0.4, 0.4]))
    solve(g, _Q)  # (a new grasp: its FLRS inputs and the solve in one compiled call)
    solve(g, _Q, history=True)
    # a new grasp's FLRS inputs on their own (a Solver of its own, options)
    solve(Grasp(np.array(_P), np.array(_N), 0.4), _Q, max_iterations=30)
    solve_batch(g, _Q[None, :])
    solve_many(np.array([_P]), np.array([_N]), 0.4, _Q, method="flrs")


def _warm_exact() -> None:
    """Warm-up, second half: the exact solver (cold, warm, weighted, batch), its tables'
    own call, the grasp's frame, certify, solve_many's exact loops (an infeasible row
    included) and wrench_capacity's compiled kernel."""
    from . import exact
    from . import frame as _frame
    from .many import solve_many
    from .model import wrench_capacity
    from .result import certify

    g = Grasp(np.array(_P), np.array(_N), np.array([0.4, 0.4, 0.4]))
    r = solve(g, _Q, method="optimal")
    solve(g, _Q, method="optimal", warm_start=r)
    solve(g, _Q, method="optimal", weights=[1.0, 2.0, 3.0])
    solve_batch(g, _Q[None, :], method="optimal")
    _ = exact.kernel_inputs(g).range_basis  # (the tables' own call, for Clarabel)
    # the grasp's frame (flrs_core.frame), used by certify, the range verdict and Clarabel
    certify(g, _Q, r.forces)
    _frame.dual_to_frame(g.frame, _frame.dual_from_frame(g.frame, _Q))
    P = np.array([_P])
    solve_many(P, np.array([_N]), 0.4, np.array([[[0.0, 0, 0, 0, 0, 1.0], _Q]]))
    solve_many(P, np.array([_N]), 0.4, _Q, weights=1.0)
    # every contact under a ceiling: the capacity kernel
    wrench_capacity(Grasp(np.array(_P), np.array(_N), 0.4, max_normal_force=2.0), _Q)

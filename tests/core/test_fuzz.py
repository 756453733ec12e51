"""Fuzz every public function of flrs_core with malformed input.

Each malformed argument must raise :class:`FLRSInputError` whose ``argument`` names it
(for solver options: the option's name); nothing else may escape (no TypeError,
ZeroDivisionError, numba errors, LinAlgError, RuntimeWarning - pytest.ini makes
warnings errors).  Values that are odd but legal (1e-300, collinear contacts) may
instead return, and then the result must be honest (checked independently).

Unknown *keyword arguments* of the fixed-signature functions (Grasp, sphere_grasp, ...)
raise Python's own TypeError, as any Python function does; solve/solve_batch take their
options as data (``**options``) and refuse unknown ones with FLRSInputError.
"""

from __future__ import annotations

import warnings

import _reliability_helpers as H
import numpy as np

import flrs_core
from flrs_core import METHODS, FLRSInputError, Grasp, Status, solve, solve_batch

P4 = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
N4 = -P4
G = Grasp(P4, N4, 0.5)
Q = np.array([0.3, 0.2, 0.1, 0.1, 0.0, -0.1])


class _Weird:
    def __array__(self, *a, **k):
        raise RuntimeError("no array for you")


def bad_arrays(shape, huge=True, empty=True, none=True):
    """Malformed stand-ins for a float array of ``shape`` (must all be refused).

    ``huge``: include values above the magnitude limit (1e300, -1e60), malformed only
    for magnitudes (positions, wrenches, friction), not for directions or weights.
    ``empty``: include (0, ...) arrays.  ``none``: include None (an optional argument's
    default)."""
    good = np.ones(shape)
    out = []
    for v in (np.nan, np.inf, -np.inf):
        for idx in {(0,) * len(shape), tuple(s - 1 for s in shape)}:
            a = good.copy()
            a[idx] = v
            out.append(a)
            out.append(a.tolist())
    if huge:
        out += [np.full(shape, 1e300), np.full(shape, -1e60)]  # above the magnitude limit
    if empty:
        out += [np.zeros((0,) + shape[1:]) if len(shape) > 1 else np.zeros((0, 1))]
    if none:
        out += [None]
    out += [
        np.ones(shape[:-1] + (shape[-1] + 1,)),
        np.ones(shape[:-1] + (shape[-1] - 1,)),
        np.ones(shape + (1,)),
        np.ones((1,) + shape),
        np.ones(shape).ravel()[:1],
        np.zeros((0,)) if len(shape) > 1 else np.zeros((0, 0)),
        1.0,
        0,
        [],
        [[]],
        "abc",
        b"abc",
        "1.0",
        {"a": 1},
        {1, 2},
        object(),
        _Weird(),
        np.ones(shape, dtype=complex),
        np.ones(shape, dtype=bool),
        np.ones(shape).astype(str),
        np.full(shape, None, dtype=object),
        np.array(np.ones(shape), dtype=object),
        good.tolist()[:-1] + [[1, 2]] if len(shape) > 1 else [1.0] * (shape[0] - 1) + [[1.0, 2.0]],
        [good.tolist(), [1.0]],
        np.ones(shape, dtype=np.float16) * np.float16(np.inf),
        np.ma.masked_invalid(np.full(shape, np.nan)),
    ]
    if len(shape) == 1:
        out.append(np.ones(2 * shape[0])[::2] * np.nan)
    return out


BAD_SCALARS = [
    np.nan,
    np.inf,
    -np.inf,
    None,
    "0.1",
    b"x",
    [0.1],
    (0.1,),
    {"a": 1},
    1j,
    np.array([0.1, 0.2]),
    object(),
    True,
    np.bool_(False),
    _Weird(),
]


class Fuzz:
    def __init__(self):
        self.cases = 0
        self.failures = []

    def expect_refused(self, label, argument, fn, *args, **kwargs):
        self.cases += 1
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                out = fn(*args, **kwargs)
        except FLRSInputError as exc:
            allowed = argument if isinstance(argument, tuple) else (argument,)
            argument = exc.argument if exc.argument in allowed else allowed[0]
            if exc.argument != argument:
                self.failures.append(
                    f"{label}: FLRSInputError names {exc.argument!r}, expected {argument!r}: {exc}"
                )
            elif not str(exc).startswith(f"{argument}: ") or len(str(exc)) <= len(argument) + 3:
                self.failures.append(f"{label}: message does not explain: {exc}")
            return None
        except Exception as exc:  # noqa: BLE001 - this is what the fuzz looks for
            self.failures.append(f"{label}: {type(exc).__name__}: {str(exc)[:200]}")
            return None
        self.failures.append(f"{label}: accepted, returned {type(out).__name__}")
        return out

    def refused_or_honest(self, label, argument, grasp, wrench, fn, *args, **kwargs):
        """Legal-but-odd input: FLRSInputError naming ``argument``, or an honest result."""
        self.cases += 1
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                r = fn(*args, **kwargs)
        except FLRSInputError as exc:
            if argument is not None and exc.argument != argument:
                self.failures.append(
                    f"{label}: FLRSInputError names {exc.argument!r}, expected {argument!r}"
                )
            return
        except Exception as exc:  # noqa: BLE001
            self.failures.append(f"{label}: {type(exc).__name__}: {str(exc)[:200]}")
            return
        if hasattr(r, "status") and isinstance(r.status, Status):
            if not r.message:
                self.failures.append(f"{label}: empty message")
            if r.status is Status.CONVERGED:
                p = H.validity_problems(grasp, wrench, r.forces)
                if p:
                    self.failures.append(f"{label}: CONVERGED but {p[0]}")


def _grasp_kwargs(**over):
    kw = dict(positions=P4, normals=N4, friction=0.5)
    kw.update(over)
    return kw


def fuzz_geometry(f: Fuzz):
    for i, bad in enumerate(bad_arrays((4, 3))):
        f.expect_refused(
            f"Grasp positions #{i}", "positions", Grasp, **_grasp_kwargs(positions=bad)
        )
    for i, bad in enumerate(bad_arrays((4, 3), huge=False)):
        f.expect_refused(f"Grasp normals #{i}", "normals", Grasp, **_grasp_kwargs(normals=bad))
    for i, bad in enumerate(bad_arrays((4, 3), empty=False)):
        f.expect_refused(f"grasp_matrix #{i}", "positions", flrs_core.grasp_matrix, bad)
        f.expect_refused(
            f"internal_force_directions #{i}", "positions", flrs_core.internal_force_directions, bad
        )
    for i, bad in enumerate(bad_arrays((3,), huge=False)):
        f.expect_refused(f"contact_frame #{i}", "normal", flrs_core.contact_frame, bad)
        f.expect_refused(f"cross_product_matrix #{i}", "p", flrs_core.cross_product_matrix, bad)
        # mismatched lengths may be blamed on either angle array
        f.expect_refused(
            f"sphere_positions az #{i}",
            ("azimuth_deg", "elevation_deg"),
            flrs_core.sphere_positions,
            bad,
            [0, 0, 0],
        )
        f.expect_refused(
            f"sphere_grasp el #{i}",
            ("elevation_deg", "positions"),
            flrs_core.sphere_grasp,
            [0, 90, 180],
            bad,
        )
    for i, bad in enumerate(bad_arrays((4,))):
        if not (
            isinstance(bad, (int, float)) and not isinstance(bad, bool)
        ):  # a scalar friction is legal
            f.expect_refused(
                f"Grasp friction #{i}", "friction", Grasp, **_grasp_kwargs(friction=bad)
            )
    for i, bad in enumerate(bad_arrays((4,), none=False)):
        f.expect_refused(
            f"Grasp engagement #{i}", "engagement", Grasp, **_grasp_kwargs(engagement=bad)
        )
        f.expect_refused(f"with_engagement #{i}", "engagement", G.with_engagement, bad)
    for i, bad in enumerate(BAD_SCALARS + [0.0, -0.4, -1e-300, 1e51]):
        f.expect_refused(
            f"Grasp friction scalar #{i}", "friction", Grasp, **_grasp_kwargs(friction=bad)
        )
        f.expect_refused(
            f"sphere_grasp radius #{i}",
            "radius",
            flrs_core.sphere_grasp,
            [0, 90, 180],
            [0, 0, 0],
            bad,
        )
        f.expect_refused(
            f"sphere_grasp friction #{i}",
            "friction",
            flrs_core.sphere_grasp,
            [0, 90, 180],
            [0, 0, 0],
            1.0,
            bad,
        )
    for bad in ([0.4, 0.0, 0.3, 0.3], [0.4, -1, 0.3, 0.3], [0.4, 0.4, 0.4, 1e60]):
        f.expect_refused(f"Grasp friction {bad}", "friction", Grasp, **_grasp_kwargs(friction=bad))
    for bad in ([1.0, 1.0, 1.5, 1.0], [-1e-12, 1, 1, 1], [1, 1, 1, 1 + 1e-12], [2, 0, 0, 0]):
        f.expect_refused(
            f"Grasp engagement {bad}", "engagement", Grasp, **_grasp_kwargs(engagement=bad)
        )
        f.expect_refused(f"with_engagement {bad}", "engagement", G.with_engagement, bad)
    for i, bad in enumerate(
        [
            [1, 0, 2, 0],
            [0.5, 0, 0, 0],
            "abcd",
            [True, False],
            [[True]] * 4,
            [None] * 4,
            [[1], 2, 3, 4],
            np.ones(4, dtype=complex),
            1,
            _Weird(),
        ]
    ):
        f.expect_refused(
            f"Grasp bidirectional #{i}", "bidirectional", Grasp, **_grasp_kwargs(bidirectional=bad)
        )
    # geometry that is refused: coincident contacts, zero normals, one contact
    coincident = P4.copy()
    coincident[1] = coincident[0] + 1e-12
    f.expect_refused("coincident", "positions", Grasp, coincident, N4, 0.5)
    f.expect_refused("all coincide", "positions", Grasp, np.zeros((4, 3)), N4, 0.5)
    f.expect_refused("one contact", "positions", Grasp, P4[:1], N4[:1], 0.5)
    f.expect_refused("huge coords", "positions", Grasp, P4 * 1e300, N4, 0.5)
    f.expect_refused(
        "sphere huge radius",
        ("radius", "positions"),
        flrs_core.sphere_grasp,
        [0, 90, 180],
        [0, 0, 0],
        1e300,
    )
    f.expect_refused(
        "ifd coincident", "positions", flrs_core.internal_force_directions, coincident[:2] * 0
    )
    for scale in (0.0, 1e-300, 1e-20):
        zero = N4.copy()
        zero[2] *= scale
        f.expect_refused(f"zero normal {scale}", "normals", Grasp, P4, zero, 0.5)
        f.expect_refused(
            f"contact_frame zero {scale}", "normal", flrs_core.contact_frame, N4[2] * scale
        )
    f.expect_refused("normals shape", "normals", Grasp, P4, N4[:3], 0.5)
    # legal but odd: must build, or refuse naming the argument, and never warn
    for label, P, N in (
        ("collinear", np.array([[-1.0, 0, 0], [0, 0, 0], [1, 0, 0], [2, 0, 0]]), N4),
        ("huge normals", P4, N4 * 1e300),
        ("tiny coords", P4 * 1e-300, N4),
        ("nearly coincident", np.vstack([P4[:3], P4[0] + 1e-8]), N4),
    ):
        f.refused_or_honest(label, "positions", None, None, Grasp, P, N, 0.5)


def fuzz_solvers(f: Fuzz):
    g2 = Grasp(P4[:2], N4[:2], 0.4)
    for i, bad in enumerate(bad_arrays((6,))):
        for method in METHODS:
            f.expect_refused(f"solve wrench #{i} {method}", "wrench", solve, G, bad, method=method)
    for i, bad in enumerate(bad_arrays((6,), huge=False)):  # certify: any finite wrench
        f.expect_refused(
            f"certify wrench #{i}", "wrench", flrs_core.certify, G, bad, np.zeros((4, 3))
        )
        f.expect_refused(
            f"wrench_residual wrench #{i}",
            "wrench",
            flrs_core.wrench_residual,
            G,
            np.zeros((4, 3)),
            bad,
        )
    for i, bad in enumerate(bad_arrays((3, 6), empty=False)):  # (0, 6): an empty batch is legal
        for method in METHODS:
            f.expect_refused(
                f"solve_batch wrenches #{i} {method}",
                "wrenches",
                solve_batch,
                G,
                bad,
                method=method,
            )
    for i, bad in enumerate(bad_arrays((4, 3))):
        if isinstance(bad, np.ndarray) and bad.dtype.kind == "f" and bad.shape == (4, 3):
            continue  # non-finite or huge forces: certify reports them invalid (below)
        if (
            isinstance(bad, list)
            and len(bad) == 4
            and all(isinstance(x, list) and len(x) == 3 for x in bad)
        ):
            continue
        f.expect_refused(f"certify forces #{i}", "forces", flrs_core.certify, G, Q, bad)
        f.expect_refused(
            f"friction_margin forces #{i}", "forces", flrs_core.friction_margin, G, bad
        )
        f.expect_refused(
            f"wrench_residual forces #{i}", "forces", flrs_core.wrench_residual, G, bad, Q
        )
    for bad in (np.full((4, 3), np.nan), np.full(12, np.inf)):
        f.cases += 1
        ok, res, marg, why = flrs_core.certify(G, Q, bad)
        if ok or not why:
            f.failures.append("certify accepted non-finite forces")
        f.expect_refused("friction_margin nan", "forces", flrs_core.friction_margin, G, bad)
    for bad in (None, "grasp", 3, P4, object(), G.grasp_matrix):
        for method in METHODS:
            f.expect_refused(
                f"solve grasp {type(bad).__name__} {method}", "grasp", solve, bad, Q, method=method
            )
            f.expect_refused(
                f"solve_batch grasp {type(bad).__name__} {method}",
                "grasp",
                solve_batch,
                bad,
                Q[None],
                method=method,
            )
        f.expect_refused(
            f"certify grasp {type(bad).__name__}",
            "grasp",
            flrs_core.certify,
            bad,
            Q,
            np.zeros((4, 3)),
        )
        f.expect_refused(
            f"friction_margin grasp {type(bad).__name__}",
            "grasp",
            flrs_core.friction_margin,
            bad,
            np.zeros((4, 3)),
        )
        f.expect_refused(
            f"wrench_residual grasp {type(bad).__name__}",
            "grasp",
            flrs_core.wrench_residual,
            bad,
            np.zeros((4, 3)),
            Q,
        )
    for bad in (
        "FLRS",
        "exact",
        "",
        None,
        1,
        ["flrs"],
        ("flrs",),
        np.array(["flrs", "auto"]),
        np.str_("nope"),
        b"flrs",
    ):
        f.expect_refused(f"solve method {bad!r}", "method", solve, G, Q, method=bad)
        f.expect_refused(
            f"solve_batch method {bad!r}", "method", solve_batch, G, Q[None], method=bad
        )

    # FLRS options (flrs and auto, solve and solve_batch)
    bad_options = {
        "convergence_offset": BAD_SCALARS + [-0.01, -1e-300],
        "stability_offset": BAD_SCALARS + [-0.01],
        "max_iterations": [-1, 1.5, 3.0, "3", None, True, np.nan, 10**7, [3]],
        "extrapolate": [1, 0, "yes", None, np.nan, [True]],
        "relative_offset": [1, "no", None, [False]],
        "apply_c_max": [1, "no", None],
        "history": [1, "yes", None],
        "weighting": ["Fuzzy", "", None, 1, ["fuzzy"]],
        "analytic_exponent": [0, 2, 4, -1, 1.0, 3.5, "3", None, True, 101],
        "rule_base": bad_arrays((7, 7))
        + [np.zeros((7, 7)), np.full((7, 7), 8), np.full((7, 7), 1.5)],
        "input_centers": bad_arrays((7,)) + [np.zeros(7), np.arange(7)[::-1] * 1.0],
        "output_singletons": bad_arrays((7,), huge=False),
        "output_areas": bad_arrays((7,), huge=False) + [np.zeros(7), -np.ones(7)],
        "bogus": [1, None],
        "cone_shift": [0.1],  # an exact option: unknown to FLRS
    }
    for name, values in bad_options.items():
        for i, bad in enumerate(values):
            for method in ("flrs", "auto"):
                f.expect_refused(
                    f"solve {method} {name} #{i}", name, solve, G, Q, method=method, **{name: bad}
                )
                if name != "history" or bad is not None:
                    f.expect_refused(
                        f"solve_batch {method} {name} #{i}",
                        name,
                        solve_batch,
                        G,
                        Q[None],
                        method=method,
                        **{name: bad},
                    )
    f.expect_refused("solve_batch history=True", "history", solve_batch, G, Q[None], history=True)
    # exact options
    exact_bad = {
        "cone_shift": BAD_SCALARS + [-0.1],
        "weights": bad_arrays((4,), huge=False, none=False) + [np.zeros(4), -np.ones(4), 1.0],
        "warm_start": [np.full(6, np.nan), np.ones(5), "x", [1j] * 6, np.ones((6, 1))],
        "max_iterations": [-1, 2.5, "3", None, True],
        "tol": [0.0, -1e-9, 1.0, "1e-9", None, np.nan, 1],
        "convergence_offset": [0.05],
        "bogus": [1],
    }
    for name, values in exact_bad.items():
        for i, bad in enumerate(values):
            for method in ("optimal", "clarabel"):
                val = (
                    1
                    if method == "clarabel" and name in ("warm_start", "max_iterations", "tol")
                    else bad
                )
                f.expect_refused(
                    f"solve {method} {name} #{i}", name, solve, G, Q, method=method, **{name: val}
                )
                f.expect_refused(
                    f"solve_batch {method} {name} #{i}",
                    name,
                    solve_batch,
                    G,
                    Q[None],
                    method=method,
                    **{name: val},
                )
            if name not in ("convergence_offset",):
                # fallback options of auto: refused when the fallback runs
                # (max_iterations=0 forces it)
                f.expect_refused(
                    f"auto fallback {name} #{i}",
                    "fallback_options" if name == "bogus" else name,
                    solve,
                    G,
                    Q + np.array([0, 0, 0, 0, 0, 2.0]),
                    method="auto",
                    max_iterations=0,
                    fallback_options={name: bad},
                )
                # ...and up front, while FLRS still converges (not first in the control loop's
                # worst moment), for solve and solve_batch
                f.expect_refused(
                    f"auto fallback up front {name} #{i}",
                    "fallback_options" if name == "bogus" else name,
                    solve,
                    G,
                    Q,
                    method="auto",
                    fallback_options={name: bad},
                )
                f.expect_refused(
                    f"auto batch fallback up front {name} #{i}",
                    "fallback_options" if name == "bogus" else name,
                    solve_batch,
                    G,
                    Q[None],
                    method="auto",
                    fallback_options={name: bad},
                )
    for bad in ([("tol", 1)], "tol", 1, {1: 2}, {"zzz": 1}, {"convergence_offset": 0.1}):
        f.expect_refused(
            f"auto fallback_options {bad!r}",
            "fallback_options",
            solve,
            G,
            Q,
            method="auto",
            fallback_options=bad,
        )
        f.expect_refused(
            f"auto batch fallback_options {bad!r}",
            "fallback_options",
            solve_batch,
            G,
            Q[None],
            method="auto",
            fallback_options=bad,
        )
        f.expect_refused(
            f"flrs fallback_options {bad!r}", "fallback_options", solve, G, Q, fallback_options=bad
        )

    # legal but odd: tiny / large wrenches, degenerate grasps, zero wrench, tiny offsets
    odd_grasps = [
        G,
        g2,
        Grasp(P4 * 1e-3, N4, 1e-6),
        Grasp(P4, N4, 1e6),
        Grasp(P4, N4, 0.5, engagement=[0, 1e-9, 1, 0.5]),
        Grasp(P4, N4, 0.5, bidirectional=[True, False, False, True]),
    ]
    odd_wrenches = [
        np.zeros(6),
        -np.zeros(6),
        Q * 1e-300,
        Q * 1e-170,
        Q * 1e-9,
        Q * 1e45,
        np.array([0, 0, 0, 5e-324, 0, 0]),
        np.array([1e50, 0, 0, 0, 0, 0]),
    ]
    for gi, g in enumerate(odd_grasps):
        for wi, w in enumerate(odd_wrenches):
            for method in METHODS:
                f.refused_or_honest(
                    f"odd g{gi} w{wi} {method}", "wrench", g, w, solve, g, w, method=method
                )
            for opts in (
                {"convergence_offset": 0.0},
                {"convergence_offset": 1e-300},
                {"convergence_offset": 1e40, "stability_offset": 1e40},
                {"relative_offset": True},
                {"output_areas": np.full(7, 1e-320)},
                {"output_areas": np.full(7, 1e300)},
                {"output_singletons": np.full(7, 1e300)},
                {"input_centers": np.arange(7) * 1e-310},
                {"max_iterations": 0},
                {"apply_c_max": True, "weighting": "analytic", "analytic_exponent": 99},
            ):
                f.refused_or_honest(f"odd g{gi} w{wi} {opts}", None, g, w, solve, g, w, **opts)
                f.refused_or_honest(
                    f"odd batch g{gi} w{wi} {opts}", None, g, w, solve_batch, g, w[None], **opts
                )


def test_fuzz_every_public_function():
    f = Fuzz()
    fuzz_geometry(f)
    fuzz_solvers(f)
    print(f"\nfuzz: {f.cases} malformed or odd inputs tried, {len(f.failures)} failures")
    assert not f.failures, "\n".join(f.failures[:60]) + f"\n... {len(f.failures)} in all"
    assert f.cases >= 2500

"""flrs_core.Solver: the same answers as solve()/solve_batch(), bit for bit, on every
method and path; options checked once; update(); the warm start it holds."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import flrs_core
from flrs_core import SEED_GRASPS, FLRSInputError, Grasp, Solver, Status, exact, solve, solve_batch
from flrs_core.constants import WARM_KEEP_ANGLE, WARM_KEEP_MOVE
from flrs_core.random_grasps import random_instances
from flrs_core.solver import nearby

G3 = SEED_GRASPS[3]
Q = np.array([1.0, 0.5, 0.0, 0.0, 0.0, 0.0])
PLANAR = np.array(
    [[np.cos(i * np.pi / 36), np.sin(i * np.pi / 36), 0, 0, 0, 0] for i in range(1, 73)]
)
TWO = Grasp([[1, 0, 0], [-1, 0, 0]], [[-1, 0, 0], [1, 0, 0]], 0.4)
MOMENT = np.array([1.0, 0, 0, 1.0, 0, 0])  # a moment about the two contacts' axis


def _same_array(a, b):
    if a is None or b is None:
        assert a is None and b is None
    else:
        np.testing.assert_array_equal(a, b)


def assert_same(a, b):
    """Two SolveResults equal field by field, arrays bit for bit."""
    assert type(a) is type(b)
    for name in a._fields:
        x, y = getattr(a, name), getattr(b, name)
        if name == "history":
            assert (x is None) == (y is None)
            if x is not None:
                assert x.keys() == y.keys()
                for k in x:
                    np.testing.assert_array_equal(x[k], y[k])
        elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            _same_array(x, y)
        elif isinstance(x, float) and np.isnan(x):
            assert np.isnan(y), name
        else:
            assert x == y, name


def assert_same_batch(a, b):
    for name in a._fields:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            assert x == y, name


def _hard_instances(m=6, count=6):
    """Random instances on which FLRS does not converge (auto falls back), feasible."""
    out = []
    for inst in random_instances(seed=3, m=m, count=200):
        r = solve(inst.grasp, inst.wrench)
        if not r.converged and exact.solve_optimal(inst.grasp, inst.wrench).converged:
            out.append(inst)
            if len(out) == count:
                break
    assert out
    return out


CASES = [
    ("flrs", G3, Q, {}),
    ("flrs", G3, Q, {"max_iterations": 1}),  # not converged
    ("flrs", G3, Q, {"history": True}),
    ("flrs", G3, Q, {"convergence_offset": "auto", "rule_base": "tuned"}),
    ("flrs", G3, Q, {"weighting": "analytic", "stability_offset": 0.1}),
    ("flrs", TWO, MOMENT, {}),  # outside the range: the exact solver's verdict
    ("auto", G3, Q, {}),
    ("auto", G3, Q, {"max_iterations": 0}),  # the fallback answers
    ("auto", G3, Q, {"max_iterations": 0, "fallback_options": {"cone_shift": 0.05}}),
    ("auto", TWO, MOMENT, {}),
    ("optimal", G3, Q, {}),
    ("optimal", G3, Q, {"cone_shift": 0.05, "weights": [1.0, 2.0, 3.0]}),
    ("optimal", TWO, MOMENT, {}),  # infeasible, with a certificate
    ("clarabel", G3, Q, {}),
    ("clarabel", G3, Q, {"cone_shift": 0.05}),
]


@pytest.mark.parametrize(("method", "grasp", "wrench", "options"), CASES)
def test_solver_solve_equals_solve(method, grasp, wrench, options):
    s = Solver(grasp, method, **options)
    mine = s.solve(wrench)
    assert_same(mine, solve(grasp, wrench, method=method, **options))
    if mine.status is Status.INFEASIBLE:
        assert mine.certificate is not None


@pytest.mark.parametrize(("method", "grasp", "wrench", "options"), CASES)
def test_solver_batch_equals_solve_batch(method, grasp, wrench, options):
    if options.get("history"):
        with pytest.raises(FLRSInputError) as info:
            Solver(grasp, method, **options).solve_batch(wrench[None])
        assert info.value.argument == "history"
        return
    Qs = np.vstack([wrench, PLANAR[::9], wrench * 1e-3])
    mine = Solver(grasp, method, **options).solve_batch(Qs)
    assert_same_batch(mine, solve_batch(grasp, Qs, method=method, **options))


def test_fallbacks_of_random_grasps_equal_solve():
    """auto on instances FLRS does not solve: Solver.solve is solve() with the previous
    fallback's dual as the fallback's warm start."""
    for inst in _hard_instances():
        s = Solver(inst.grasp, "auto")
        warm = None
        for Q_ in (inst.wrench, inst.wrench * 1.01, inst.wrench * 0.99):
            mine = s.solve(Q_)
            fb = {} if warm is None else {"fallback_options": {"warm_start": warm}}
            ref = solve(inst.grasp, Q_, method="auto", **fb)
            assert_same(mine, ref)
            assert mine.fallbacks == 1 and mine.converged and mine.dual is not None
            warm = ref.dual


def test_optimal_warm_chain_equals_solve_with_the_previous_dual():
    inst = next(
        i for i in random_instances(seed=5, m=7, count=30) if solve(i.grasp, i.wrench).converged
    )
    g, Q0 = inst.grasp, inst.wrench
    s = Solver(g, "optimal")
    mine = []
    for k in range(40):
        a = 1e-3 * k
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
        Qk = np.concatenate([R @ Q0[:3], R @ Q0[3:]])
        mine.append((Qk, s.solve(Qk)))
    prev = None
    for Qk, r in mine:
        ref = solve(g, Qk, method="optimal", warm_start=prev)
        assert_same(r, ref)
        prev = ref
    # the warm start helps: the chain takes fewer iterations than cold solves
    cold = [solve(g, Qk, method="optimal").iterations for Qk, _ in mine[1:]]
    assert sum(r.iterations for _, r in mine[1:]) < sum(cold)


def test_warm_start_false_solves_cold_and_a_given_start_is_the_first():
    s = Solver(G3, "optimal", warm_start=False)
    for Qk in PLANAR[:5]:
        assert_same(s.solve(Qk), solve(G3, Qk, method="optimal"))
    start = solve(G3, PLANAR[10], method="optimal")
    s = Solver(G3, "optimal", warm_start=start)
    # (on a copy of the grasp: G3's own data still holds the record of the solve that
    # gave ``start``, which the kernel would reuse - the same answer to rounding)
    fresh = copy.copy(G3)
    ref = solve(fresh, PLANAR[11], method="optimal", warm_start=start)
    assert_same(s.solve(PLANAR[11]), ref)


def test_a_solver_has_its_own_pages_and_reuse_record():
    """Solving through a Solver leaves the grasp's own exact data (what
    exact.solve_optimal(grasp) uses) untouched, and the other way round."""
    g = Grasp(G3.positions, G3.normals, 0.4)
    exact.solve_optimal(g, Q)
    page = exact.kernel_inputs(g).page
    work = page[0].copy()
    s = Solver(g, "optimal")
    for Qk in PLANAR[:20]:
        s.solve(Qk)
    assert exact.kernel_inputs(g).page is page
    np.testing.assert_array_equal(page[0], work)
    kept = s.solve(Q)
    for Qk in PLANAR[20:40]:
        exact.solve_optimal(g, Qk)
    np.testing.assert_array_equal(kept.forces, s.solve(Q).forces)


def test_options_are_checked_once_at_construction():
    for method, options, name in (
        ("flrs", {"max_iterations": -1}, "max_iterations"),
        ("flrs", {"no_such": 1}, "no_such"),
        ("auto", {"fallback_options": {"tol": "abc"}}, "tol"),
        ("auto", {"fallback_options": {"nope": 1}}, "fallback_options"),
        ("optimal", {"cone_shift": -1.0}, "cone_shift"),
        ("optimal", {"weights": [1.0, 2.0]}, "weights"),
        ("optimal", {"warm_start": np.full(6, np.nan)}, "warm_start"),
        ("optimal", {"tol": 1.0}, "tol"),
        ("optimal", {"convergence_offset": 0.1}, "convergence_offset"),
        ("clarabel", {"cone_shift": float("nan")}, "cone_shift"),
    ):
        with pytest.raises(FLRSInputError) as info:
            Solver(G3, method, **options)
        assert info.value.argument == name, (method, options)
    with pytest.raises(FLRSInputError) as info:
        Solver(G3, "fast")
    assert info.value.argument == "method"
    with pytest.raises(FLRSInputError) as info:
        Solver("not a grasp", "flrs")
    assert info.value.argument == "grasp"
    with pytest.raises(FLRSInputError) as info:
        Solver(G3, "flrs").solve([1.0, 0, 0])
    assert info.value.argument == "wrench"


def test_properties_are_read_only():
    s = Solver(G3, "optimal", cone_shift=0.05)
    assert s.grasp is G3 and s.method == "optimal" and dict(s.options) == {"cone_shift": 0.05}
    with pytest.raises(TypeError):
        s.options["cone_shift"] = 1.0  # type: ignore[index]
    with pytest.raises(AttributeError):
        s.method = "flrs"  # type: ignore[misc]
    assert Solver(G3).method == "auto"


def _moved(g: Grasp, d: float, seed=0) -> Grasp:
    rng = np.random.default_rng(seed)
    return Grasp(
        g.positions + d * g.scale * rng.uniform(-1, 1, g.positions.shape) / np.sqrt(3),
        g.normals,
        g.friction,
        engagement=g.engagement,
        bidirectional=g.bidirectional,
    )


class _Named(Grasp):
    __slots__ = ("name",)


class _Loose(_Named):  # no __slots__: instances have a __dict__
    pass


def _every_slot(cls):
    return [n for k in cls.__mro__ for n in getattr(k, "__slots__", ()) if n != "__weakref__"]


@pytest.mark.parametrize("cls", [Grasp, _Named, _Loose])
def test_a_solvers_copy_of_the_grasp_shares_every_field_but_the_cache(cls):
    g = cls(G3.positions, G3.normals, 0.7, min_normal_force=0.1, torsional_friction=0.01)
    if cls is not Grasp:
        g.name = "thumb"
    if cls is _Loose:
        g.note = "loose"
    _ = (g.rank, g.frame, g.internal_directions)  # some derived tables made, some not
    solve(g, Q, method="optimal")  # a cache of its own
    t = g._shared_copy()
    assert type(t) is cls and t._cache is None and g._cache is not None
    for name in _every_slot(cls):
        if name not in ("_cache", "__dict__"):
            assert getattr(t, name) is getattr(g, name), name
    if cls is _Loose:
        assert t.note == "loose"
    assert_same(Solver(t, "optimal").solve(Q), solve(g, Q, method="optimal"))


def _nearby_by_definition(a: Grasp, b: Grasp) -> bool:
    """The warm-keep rule of Solver.update written out in numpy (constants.WARM_KEEP_*)."""
    if (
        a.m != b.m
        or not np.array_equal(a.bidirectional, b.bidirectional)
        or not np.array_equal(a.engagement == 0.0, b.engagement == 0.0)
    ):
        return False
    moved = np.max(np.linalg.norm(a.positions - b.positions, axis=1))
    cos_turn = np.min(np.sum(a.normals * b.normals, axis=1))
    reach = WARM_KEEP_MOVE * max(a.scale, b.scale)
    return bool(moved <= reach and cos_turn >= np.cos(WARM_KEEP_ANGLE))


def _turned(N, angle, rng):
    """Each unit normal of N turned by ``angle`` [rad] about a random perpendicular axis."""
    axis = np.cross(N, rng.normal(size=N.shape))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return np.cos(angle) * N + np.sin(angle) * np.cross(axis, N)


def test_nearby_follows_the_warm_keep_rule_on_both_sides_of_each_limit():
    rng = np.random.default_rng(3)
    seen = {True: 0, False: 0}
    for inst in random_instances(seed=11, m=4, count=60):
        g = inst.grasp
        P, N = g.positions, g.normals
        f = rng.uniform(0.8, 1.2)  # around the limits: 0.8 - 1.2 of WARM_KEEP_*
        kind = rng.integers(5)
        s, b = g.engagement.copy(), g.bidirectional.copy()
        if kind == 0:  # moved
            P = P + f * WARM_KEEP_MOVE * g.scale * _turned(N, np.pi / 2, rng)
        elif kind == 1:  # turned
            N = _turned(N, f * WARM_KEEP_ANGLE, rng)
        elif kind == 2:  # one contact disengaged
            s[rng.integers(4)] = 0.0
        elif kind == 3:  # one contact bi-directional
            b[rng.integers(4)] = True
        h = Grasp(P, N, g.friction, engagement=s, bidirectional=b)
        want = _nearby_by_definition(g, h)
        assert nearby(g, h) is want and nearby(h, g) is _nearby_by_definition(h, g)
        seen[want] += 1
    assert nearby(G3, SEED_GRASPS[4]) is False  # another number of contacts
    assert min(seen.values()) >= 10


@pytest.mark.parametrize("method", ["flrs", "auto", "optimal", "clarabel"])
def test_update_equals_a_fresh_solver_on_the_new_grasp(method):
    inst = next(
        i for i in random_instances(seed=7, m=5, count=30) if solve(i.grasp, i.wrench).converged
    )
    opts = {"max_iterations": 0} if method == "auto" else {}
    s = Solver(inst.grasp, method, **opts)
    r0 = s.solve(inst.wrench)
    near = _moved(inst.grasp, 0.01)  # moved by 1 % of its size: the warm start is kept
    s.update(near)
    assert s.grasp is near
    keep = {}
    if method == "optimal":
        keep = {"warm_start": r0.dual}
    elif method == "auto":
        keep = {"fallback_options": {"warm_start": r0.dual}}
    assert_same(s.solve(inst.wrench), Solver(near, method, **opts, **keep).solve(inst.wrench))
    far = _moved(inst.grasp, 0.5, seed=1)  # moved by half its size: cold
    s.update(far)
    assert_same(s.solve(inst.wrench), Solver(far, method, **opts).solve(inst.wrench))
    other = SEED_GRASPS[4]  # another number of contacts: cold
    s.update(other)
    assert_same(s.solve(Q), Solver(other, method, **opts).solve(Q))


def test_update_rechecks_grasp_dependent_options_and_keeps_the_solver_on_error():
    s = Solver(G3, "optimal", weights=[1.0, 2.0, 3.0])
    r = s.solve(Q)
    with pytest.raises(FLRSInputError) as info:
        s.update(SEED_GRASPS[4])  # three weights, four contacts
    assert info.value.argument == "weights"
    assert s.grasp is G3
    ref = solve(G3, PLANAR[3], method="optimal", weights=[1.0, 2.0, 3.0], warm_start=r)
    assert_same(s.solve(PLANAR[3]), ref)
    f = Solver(G3, "flrs", convergence_offset="auto")
    g = Grasp(G3.positions, G3.normals, 0.9)  # the auto offset follows the friction
    f.update(g)
    assert_same(f.solve(Q), solve(g, Q, convergence_offset="auto"))


def test_solver_batch_then_solve_continues_the_warm_chain():
    s = Solver(G3, "optimal")
    b = s.solve_batch(PLANAR[:4])
    ref = solve_batch(G3, PLANAR[:4], method="optimal")
    assert_same_batch(b, ref)
    after = solve(G3, PLANAR[4], method="optimal", warm_start=ref.duals[-1])
    assert_same(s.solve(PLANAR[4]), after)


def test_solve_keeps_one_solver_per_option_set_on_the_grasp():
    g = Grasp(G3.positions, G3.normals, 0.4)
    for _ in range(3):
        solve(g, Q)
        solve(g, Q, max_iterations=5)
        solve(g, Q, method="optimal", cone_shift=0.01, warm_start=np.zeros(6))
    solvers = [x for x in g._cache.values() if isinstance(x, Solver)]
    assert len(solvers) == 3
    for k in range(flrs_core.solver.SOLVERS_PER_GRASP + 5):
        solve(g, Q, max_iterations=k)
    kept = sum(isinstance(x, Solver) for x in g._cache.values())
    assert kept <= flrs_core.solver.SOLVERS_PER_GRASP

"""FLRS with normal force bounds (issue #14; an extension beyond the seed, docs/design.md
"FLRS with normal force bounds"): the error points to the admissible region (cone and
``lo_i <= f_n,i <= hi_i``), the stop test and the certification require every bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _flrs_compare import compare_with_reference

from flrs_core import SEED_GRASPS, Grasp, Status, certify, friction_margin, solve, solve_batch
from flrs_core import flrs as F
from flrs_core.errors import FLRSInputError
from flrs_core.random_grasps import random_instances
from flrs_core.studies.bounds import bounded_grasp, bounded_socp, bounds_hold
from flrs_core.studies.common import planar_wrenches


def _fn(g, forces):
    return np.einsum("ij,ij->i", forces, g.normals)


def _valid(g, Q, forces):
    ok, _, _, reason = certify(g, Q, forces)
    return ok and bounds_hold(g, forces), reason


# --------------------------------------------------------------------------------------
# the error to the admissible region (readable definition)
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(5))
def test_region_error_lands_on_the_closest_admissible_point(seed):
    """The target f + e is in the region and no sampled point of the region is closer."""
    rng = np.random.default_rng(seed)
    mu, apex, floor, ceiling = 0.5, 0.05, 0.6, 2.0
    # points of the region in the (x, rho) half-plane, sampled densely
    xs = np.linspace(floor, ceiling, 400)
    pts = [(x, r) for x in xs for r in np.linspace(0.0, mu * (x - apex), 60)]
    pts = np.array(pts)
    for _ in range(40):
        f = rng.normal(size=3) * 2.0
        e = F.admissible_region_error_local(f, mu, apex, floor, ceiling)
        t = f + e
        rho_t = math.hypot(t[1], t[2])
        assert floor - 1e-12 <= t[0] <= ceiling + 1e-12
        assert rho_t <= mu * (t[0] - apex) + 1e-12
        rho = math.hypot(f[1], f[2])
        best = np.min((pts[:, 0] - f[0]) ** 2 + (pts[:, 1] - rho) ** 2)
        assert np.linalg.norm(e) ** 2 <= best + 1e-9


def test_region_error_without_bounds_is_the_seeds():
    rng = np.random.default_rng(3)
    for _ in range(50):
        f = rng.normal(size=3)
        f[0] -= 0.5  # mostly outside the cone
        if F.cone_violation(np.array([1.0, 0, 0]) * f[0] + [0, f[1], f[2]], np.eye(3)[0], 0.4) <= 0:
            continue
        seed = F.convergence_cone_error_local(f, 0.4, 0.05)
        ours = F.admissible_region_error_local(f, 0.4, 0.05, 0.0, math.inf)
        np.testing.assert_allclose(ours, seed, rtol=0, atol=1e-15)


def test_a_contact_inside_its_cone_but_above_the_ceiling_is_pushed_back_along_the_normal():
    e = F.admissible_region_error_local(np.array([3.0, 0.2, 0.0]), 0.4, 0.05, 0.05, 1.95)
    np.testing.assert_allclose(e, [-1.05, 0.0, 0.0])


def test_margin_shrinks_to_a_quarter_of_a_narrow_band():
    assert F.bounded_convergence_margin(0.05, 0.0, 0.0, math.inf) == 0.05
    assert F.bounded_convergence_margin(0.05, 0.0, 1.0, 1.1) == pytest.approx(0.025)
    assert F.bounded_convergence_margin(0.05, 0.3, 0.0, 0.2) == 0.0  # band empty


# --------------------------------------------------------------------------------------
# ceilings and minimum grips
# --------------------------------------------------------------------------------------
def test_a_contact_above_its_ceiling_is_relaxed():
    """Ceilings half-way between the optimum's largest normal force and the unbounded
    FLRS answer's (feasible and binding by construction): FLRS relaxes the contact above
    it (its error points outward along the normal) and the answer respects every bound."""
    tested = 0
    for m in (3, 4, 5):
        g = SEED_GRASPS[m]
        for Q in planar_wrenches()[::3]:
            r0 = solve(g, Q, method="flrs")
            assert r0.converged
            feasible, Fo = bounded_socp(g, Q, np.zeros(m), np.full(m, np.inf))
            assert feasible
            f_flrs, f_opt = float(_fn(g, r0.forces).max()), float(_fn(g, Fo).max())
            if f_flrs - f_opt < 0.02:
                continue
            hi = 0.5 * (f_flrs + f_opt)
            gb = bounded_grasp(g, None, hi)
            r = solve(gb, Q, method="flrs", history=True)
            if not r.converged:
                assert r.status is Status.NOT_CONVERGED
                continue
            tested += 1
            assert np.all(_fn(gb, r.forces) <= hi + 1e-9 * max(1.0, r.force_norm))
            ok, reason = _valid(gb, Q, r.forces)
            assert ok, reason
            # some contact went above the ceiling on the way, and its error pointed back
            fns = np.einsum("kij,ij->ki", r.history["forces"], g.normals)
            k, i = np.argwhere(fns > hi)[0]
            assert r.history["errors"][k, i] @ g.normals[i] < 0.0
    assert tested >= 10, tested


@pytest.mark.parametrize("m", [3, 4, 5])
@pytest.mark.parametrize("grip", [0.5, 2.0])
def test_a_minimum_grip_is_reached_at_zero_wrench(m, grip):
    g = bounded_grasp(SEED_GRASPS[m], grip, None)
    r = solve(g, np.zeros(6), method="flrs")
    assert r.converged, r.message
    assert np.all(_fn(g, r.forces) >= grip - 1e-9)
    assert r.force_norm > 0.0  # the seed's model gives F = 0 here: the object drops
    ok, reason = _valid(g, np.zeros(6), r.forces)
    assert ok, reason


def test_a_minimum_grip_is_reached_under_the_seeds_wrenches():
    g = bounded_grasp(SEED_GRASPS[3], 1.0, None)
    conv = 0
    for Q in planar_wrenches()[::4]:
        r = solve(g, Q, method="flrs")
        if r.converged:
            conv += 1
            assert np.all(_fn(g, r.forces) >= 1.0 - 1e-9)
            ok, reason = _valid(g, Q, r.forces)
            assert ok, reason
    assert conv >= 12, conv


def test_band_with_grip_and_ceiling():
    g = bounded_grasp(SEED_GRASPS[4], 0.5, 2.5)
    for Q in planar_wrenches()[::9]:
        r = solve(g, Q, method="flrs")
        assert r.converged, r.message
        fn = _fn(g, r.forces)
        assert np.all(fn >= 0.5 - 1e-9) and np.all(fn <= 2.5 + 1e-9)


def test_bidirectional_ceiling_bounds_the_force_magnitude():
    g0 = SEED_GRASPS[3]
    Q = np.array([0.3, 1.0, 0.0, 0.0, 0.0, 0.0])
    gb = Grasp(g0.positions, g0.normals, 0.4, bidirectional=[False, True, False])
    r0 = solve(gb, Q, method="flrs")
    assert r0.converged
    cap = 0.8 * float(np.linalg.norm(r0.forces[1]))
    g = Grasp(
        g0.positions,
        g0.normals,
        0.4,
        bidirectional=[False, True, False],
        max_normal_force=[np.inf, cap, np.inf],
    )
    feasible, _ = bounded_socp(g, Q, g.min_normal_force, g.max_normal_force)
    r = solve(g, Q, method="flrs")
    if feasible and r.converged:
        assert np.linalg.norm(r.forces[1]) <= cap + 1e-9
    assert not (r.converged and not feasible)
    assert r.converged or not feasible or r.status is Status.NOT_CONVERGED


def test_huge_ceilings_give_the_seeds_answer():
    """A ceiling that never binds changes nothing but the code path: same iterations,
    the same forces to rounding."""
    g = SEED_GRASPS[5]
    gb = bounded_grasp(g, None, 1e6)
    for Q in planar_wrenches()[::5]:
        a = solve(g, Q, method="flrs")
        b = solve(gb, Q, method="flrs")
        assert a.iterations == b.iterations
        np.testing.assert_allclose(b.forces, a.forces, rtol=0, atol=1e-12)


def test_default_bounds_are_the_seeds_model_bit_for_bit():
    g = SEED_GRASPS[4]
    gb = Grasp(g.positions, g.normals, g.friction, min_normal_force=0.0, max_normal_force=np.inf)
    Qs = planar_wrenches()
    a = solve_batch(g, Qs, method="flrs")
    b = solve_batch(gb, Qs, method="flrs")
    assert np.array_equal(a.forces, b.forces)
    assert np.array_equal(a.iterations, b.iterations)


def test_batch_equals_solve_and_margins_cover_the_bounds():
    g = bounded_grasp(SEED_GRASPS[3], 0.5, 1.2)
    Qs = planar_wrenches()[::7]
    b = solve_batch(g, Qs, method="flrs")
    seen_bound_margin = False
    for k, Q in enumerate(Qs):
        r = solve(g, Q, method="flrs")
        assert np.array_equal(r.forces, b.forces[k]) and r.status.value == b.status[k]
        np.testing.assert_array_equal(r.friction_margin, b.friction_margin[k])
        np.testing.assert_allclose(r.friction_margin, friction_margin(g, r.forces), atol=1e-12)
        fn = _fn(g, r.forces)
        slack = np.minimum(fn - 0.5, 1.2 - fn)
        seen_bound_margin |= bool(np.any(np.abs(r.friction_margin - slack) <= 1e-12))
        if not r.converged:
            assert "outside its cone or bounds" in r.message or "stalled" in r.message
    assert seen_bound_margin


# --------------------------------------------------------------------------------------
# feasibility against an independent SOCP; every converged answer certified
# --------------------------------------------------------------------------------------
def test_flrs_with_bounds_agrees_in_feasibility_with_an_exact_socp():
    converged = binding = 0
    for m in (3, 4, 5, 6):
        for inst in random_instances(seed=40 + m, m=m, count=12):
            g, Q = inst.grasp, inst.wrench
            r0 = solve(g, Q, method="flrs")
            if not r0.converged:
                continue
            fmax = float(_fn(g, r0.forces).max())
            for lo, hi in ((0.0, 0.8 * fmax), (0.3, 1.5 * fmax), (0.0, 0.4 * fmax), (2.0, 2.2)):
                gb = bounded_grasp(g, lo, hi)
                feasible, _ = bounded_socp(gb, Q, gb.min_normal_force, gb.max_normal_force)
                r = solve(gb, Q, method="flrs")
                if r.converged:
                    converged += 1
                    assert feasible is True, (m, lo, hi)
                    ok, reason = _valid(gb, Q, r.forces)
                    assert ok, reason
                    if not bounds_hold(gb, r0.forces):
                        binding += 1
                else:
                    assert r.status in (Status.NOT_CONVERGED, Status.INFEASIBLE)
    assert converged >= 15 and binding >= 8, (converged, binding)


# --------------------------------------------------------------------------------------
# compiled kernel == readable definition on bounded grasps
# --------------------------------------------------------------------------------------
def _compare(grasp, Q, **opts):
    return compare_with_reference(grasp, Q, **opts)[1]


@pytest.mark.parametrize(
    "opts", [{}, {"stability_offset": 0.1}, {"extrapolate": False}, {"weighting": "analytic"}]
)
def test_kernel_matches_reference_on_bounded_grasps(opts):
    reasons = set()
    for m, lo, hi in ((3, 0.0, 0.9), (4, 0.5, np.inf), (5, 0.4, 1.2), (3, 1.0, 1.05)):
        g = bounded_grasp(SEED_GRASPS[m], lo, hi)
        for Q in planar_wrenches()[::12]:
            reasons.add(_compare(g, Q, **opts)["reason"])
    for inst in random_instances(seed=9, m=5, count=6):
        g = bounded_grasp(inst.grasp, [0.2, 0.0, 0.3, 0.0, 0.1], [1.5, 2.0, np.inf, 1.0, 3.0])
        reasons.add(_compare(g, inst.wrench, **opts)["reason"])
    assert "converged" in reasons


# --------------------------------------------------------------------------------------
# refusals
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw, words",
    [
        ({"min_normal_force": [0.0, -1.0, 0.0]}, ("min_normal_force", "contact 1")),
        ({"max_normal_force": [1.0, 1.0, np.nan]}, ("max_normal_force", "contact 2")),
        ({"min_normal_force": 2.0, "max_normal_force": [3.0, 1.0, 3.0]}, ("contact 1",)),
    ],
)
def test_bad_bounds_are_refused_naming_the_contact(kw, words):
    g = SEED_GRASPS[3]
    with pytest.raises(FLRSInputError) as exc:
        Grasp(g.positions, g.normals, 0.4, **kw)
    for w in words:
        assert w in str(exc.value)

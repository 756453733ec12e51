"""FLRS with normal force bounds (issue #14, an extension beyond the seed's section 8.2).

The seed's spheres (eq. 7.1, 3/4/5 contacts, mu = 0.4) under its 72 planar wrenches and
random grasps (:mod:`flrs_core.random_grasps`, m = 3..8), each solved by FLRS

* without bounds (today's model, the reference for the ceilings);
* with a ceiling on every contact at ``factor`` times the largest normal force of the
  unbounded FLRS answer of the same instance, ``factor`` in :data:`CEILING_FACTORS`
  (1.5 and 3 rarely bind: the start may still cross them; 0.9 and 0.75 always bind);
* with a ceiling half-way between the unbounded optimum's largest normal force and
  FLRS's (feasible and binding by construction), at dX = 0.05 N and 0.02 N;
* with a minimum grip :data:`MIN_GRIP` [N] on every contact (with and without the 1.5x
  ceiling), and at zero wrench (the grip that holds an object).

Feasibility of each bounded instance is decided by an independent Clarabel SOCP of the
bounded model (:func:`bounded_socp`), so that FLRS's convergence rate is counted over the
instances that can be held.  Every converged FLRS answer is checked against every bound
(and the cones and the wrench) here as well.

Files: ``bounds.csv`` (one row per instance and case), ``bounds_summary.csv`` (per
family and case: convergence over the feasible, iterations median/p99, time per solve
median/p99 against the same instances unbounded), ``bounds_planar.png`` (seed count of
iterations and norm(F) over the 72 wrench directions, 3-contact sphere, with and without
ceilings).
"""

from __future__ import annotations

import time

import numpy as np

from .. import SEED_GRASPS, Grasp, solve
from ..random_grasps import random_instances
from .common import (
    Report,
    percentile,
    planar_angles,
    planar_wrenches,
    pyplot,
    save_figure,
    seed_iterations,
    write_csv,
)

__all__ = [
    "CEILING_FACTORS",
    "MIN_GRIP",
    "bounded_grasp",
    "bounded_socp",
    "bounds_hold",
    "run_bounds",
]

#: Ceilings as multiples of the unbounded FLRS answer's largest normal force.
CEILING_FACTORS = (3.0, 1.5, 0.9, 0.75)
#: Minimum grip [N] on every contact (the wrenches are of order 1 N).
MIN_GRIP = 0.5
#: Repeats per timed solve (the median of them is the instance's time).
TIME_REPEATS = 5


def bounded_grasp(grasp: Grasp, lo=None, hi=None) -> Grasp:
    """The same contacts with normal force bounds ``lo``, ``hi`` [N] (scalars or (m,))."""
    return Grasp(
        grasp.positions,
        grasp.normals,
        grasp.friction,
        engagement=grasp.engagement,
        bidirectional=grasp.bidirectional,
        min_normal_force=lo,
        max_normal_force=hi,
    )


def bounded_socp(grasp: Grasp, wrench, lo, hi):
    """Minimum-norm forces of the bounded model by a Clarabel SOCP built here (independent
    of the solvers under study): ``min ||F||^2`` s.t. ``W F = Q``, ``||f_t,i|| <= mu_i f_n,i``,
    ``lo_i <= f_n,i <= hi_i`` (engaged cone contacts), ``||f_i|| <= hi_i`` (bi-directional),
    ``f_i = 0`` (engagement 0).  Positions are taken about their centroid, the wrench's
    moment moved there, so that the problem is well scaled.

    Returns ``(feasible, forces (m, 3) or None)``; ``feasible`` is None when Clarabel
    reports neither a solution nor infeasibility.
    """
    import clarabel
    from scipy import sparse

    m = grasp.m
    lo = np.broadcast_to(np.asarray(lo, dtype=float), (m,))
    hi = np.broadcast_to(np.asarray(hi, dtype=float), (m,))
    Q = np.asarray(wrench, dtype=float)
    c = grasp.positions.mean(axis=0)
    P = grasp.positions - c
    Qc = np.concatenate([Q[:3], Q[3:] - np.cross(c, Q[:3])])
    W = np.zeros((6, 3 * m))
    for i in range(m):
        W[:3, 3 * i : 3 * i + 3] = np.eye(3)
        px, py, pz = P[i]
        W[3:, 3 * i : 3 * i + 3] = [[0, -pz, py], [pz, 0, -px], [-py, px, 0]]
    rows, rhs, cones = [W], [Qc], [clarabel.ZeroConeT(6)]
    for i in range(m):
        sel = np.zeros((3, 3 * m))
        sel[:, 3 * i : 3 * i + 3] = np.eye(3)
        n = grasp.normals[i]
        if grasp.engagement[i] == 0.0:
            rows.append(sel)
            rhs.append(np.zeros(3))
            cones.append(clarabel.ZeroConeT(3))
            continue
        if grasp.bidirectional[i]:
            if np.isfinite(hi[i]):  # (hi, f) in the second-order cone
                A = np.zeros((4, 3 * m))
                A[1:, :] = -sel
                rows.append(A)
                rhs.append(np.array([hi[i], 0.0, 0.0, 0.0]))
                cones.append(clarabel.SecondOrderConeT(4))
            continue
        T = grasp.frames[i]  # columns n, t1, t2
        A = np.zeros((3, 3 * m))  # (mu f_n, f_t1, f_t2) in the cone
        A[0] = -grasp.friction[i] * (n @ sel)
        A[1] = -(T[:, 1] @ sel)
        A[2] = -(T[:, 2] @ sel)
        rows.append(A)
        rhs.append(np.zeros(3))
        cones.append(clarabel.SecondOrderConeT(3))
        lin, b = [], []
        if lo[i] > 0.0:  # lo - f_n <= 0
            lin.append(-(n @ sel))
            b.append(-lo[i])
        if np.isfinite(hi[i]):  # f_n - hi <= 0
            lin.append(n @ sel)
            b.append(hi[i])
        if lin:
            rows.append(np.array(lin))
            rhs.append(np.array(b))
            cones.append(clarabel.NonnegativeConeT(len(lin)))
    A = sparse.csc_matrix(np.vstack(rows))
    b = np.concatenate(rhs)
    Pm = sparse.csc_matrix(2.0 * np.eye(3 * m))
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = 1e-10
    sol = clarabel.DefaultSolver(Pm, np.zeros(3 * m), A, b, cones, s).solve()
    status = str(sol.status)
    if status in ("Solved", "AlmostSolved"):
        return True, np.asarray(sol.x).reshape(m, 3)
    if "Infeasible" in status:
        return False, None
    return None, None


def bounds_hold(grasp: Grasp, forces, atol: float = 1e-9) -> bool:
    """Every engaged contact's normal force in ``[lo_i, hi_i]`` (its magnitude below
    ``hi_i`` for a bi-directional one) to ``atol`` times ``max(||F||, 1)`` [N]."""
    F = np.asarray(forces, dtype=float)
    tol = atol * max(float(np.linalg.norm(F)), 1.0)
    on = grasp.engagement > 0.0
    fn = np.einsum("ij,ij->i", F, grasp.normals)
    cone = on & ~grasp.bidirectional
    bi = on & grasp.bidirectional
    ok = np.all(fn[cone] >= grasp.min_normal_force[cone] - tol)
    ok &= np.all(fn[cone] <= grasp.max_normal_force[cone] + tol)
    ok &= np.all(np.linalg.norm(F[bi], axis=1) <= grasp.max_normal_force[bi] + tol)
    return bool(ok)


def _timed_solve(grasp, Q, repeats, **options):
    r = solve(grasp, Q, method="flrs", **options)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        solve(grasp, Q, method="flrs", **options)
        ts.append(time.perf_counter() - t0)
    return r, float(np.median(ts))


def _cases(fmax: float, fopt: float):
    """(name, lo, hi, FLRS options) of the bounded cases for an instance whose unbounded
    FLRS answer has largest normal force ``fmax`` [N], the unbounded optimum ``fopt``."""
    out = [(f"ceiling {f:g}x", 0.0, f * fmax, {}) for f in CEILING_FACTORS]
    mid = 0.5 * (fmax + fopt)
    out.append(("ceiling half-way to optimum", 0.0, mid, {}))
    out.append(("same, dX 0.02 N", 0.0, mid, {"convergence_offset": 0.02}))
    out.append((f"grip {MIN_GRIP:g} N", MIN_GRIP, np.inf, {}))
    out.append((f"grip {MIN_GRIP:g} N, ceiling 1.5x", MIN_GRIP, max(1.5 * fmax, 2 * MIN_GRIP), {}))
    return out


def _instances(quick: bool):
    """(family, grasp, wrench) for the seed's spheres and the random grasps."""
    Qs = planar_wrenches()
    out = []
    for m in (3, 4, 5):
        out += [(f"seed m={m}", SEED_GRASPS[m], Q) for Q in (Qs[::8] if quick else Qs)]
    count = 6 if quick else 60
    for m in range(3, 9):
        for inst in random_instances(seed=140 + m, m=m, count=count):
            out.append((f"random m={m}", inst.grasp, inst.wrench))
    return out


def run_bounds(out, quick=False) -> Report:
    rep = Report("bounds")
    repeats = 2 if quick else TIME_REPEATS
    rows = []
    for family, g, Q in _instances(quick):
        r0, t0 = _timed_solve(g, Q, repeats)
        if not r0.converged:
            continue  # no unbounded FLRS answer to set the ceilings from
        fmax = float(np.max(np.einsum("ij,ij->i", r0.forces, g.normals)))
        _, Fo = bounded_socp(g, Q, np.zeros(g.m), np.full(g.m, np.inf))
        fopt = float(np.max(np.einsum("ij,ij->i", Fo, g.normals))) if Fo is not None else fmax
        rows.append(
            [family, "unbounded", 0.0, np.inf, True, True, r0.iterations, t0, t0, r0.force_norm]
        )
        for name, lo, hi, opts in _cases(fmax, fopt):
            gb = bounded_grasp(g, lo, hi)
            feasible, _ = bounded_socp(gb, Q, gb.min_normal_force, gb.max_normal_force)
            r, t = _timed_solve(gb, Q, repeats, **opts)
            if r.converged and not bounds_hold(gb, r.forces):
                raise AssertionError(f"{family} {name}: converged FLRS answer violates a bound")
            rows.append(
                [family, name, lo, hi, feasible, r.converged, r.iterations, t, t0, r.force_norm]
            )
    header = [
        "family",
        "case",
        "min_normal_force",
        "max_normal_force",
        "socp_feasible",
        "flrs_converged",
        "iterations",
        "time_s",
        "time_unbounded_s",
        "norm_flrs",
    ]
    rep.add(write_csv(out / "bounds.csv", header, rows))

    summary = []
    cases = ["unbounded"] + [c[0] for c in _cases(1.0, 1.0)]
    for group in ("seed", "random"):
        for case in cases:
            sel = [r for r in rows if r[0].startswith(group) and r[1] == case]
            feas = [r for r in sel if r[4] is True]
            if not feas:
                continue
            conv = [r for r in feas if r[5]]
            wrong = sum(1 for r in sel if r[5] and r[4] is False)
            its = [r[6] for r in conv] or [0]
            ts = np.array([r[7] for r in feas]) * 1e6
            t0s = np.array([r[8] for r in feas]) * 1e6
            summary.append(
                [
                    group,
                    case,
                    len(sel),
                    len(feas),
                    len(conv),
                    wrong,
                    percentile(its, 50),
                    percentile(its, 99),
                    percentile(ts, 50),
                    percentile(ts, 99),
                    percentile(t0s, 50),
                    percentile(t0s, 99),
                ]
            )
            rep.say(
                f"{group:6s} {case:26s}: converged {len(conv)}/{len(feas)} feasible "
                f"({len(sel)} instances), iterations median {percentile(its, 50):.0f} p99 "
                f"{percentile(its, 99):.0f}; time median {percentile(ts, 50):.1f} us p99 "
                f"{percentile(ts, 99):.1f} (unbounded {percentile(t0s, 50):.1f} / "
                f"{percentile(t0s, 99):.1f})"
            )
    header = [
        "group",
        "case",
        "instances",
        "socp_feasible",
        "flrs_converged",
        "converged_but_socp_infeasible",
        "iterations_p50",
        "iterations_p99",
        "time_us_p50",
        "time_us_p99",
        "time_unbounded_us_p50",
        "time_unbounded_us_p99",
    ]
    rep.add(write_csv(out / "bounds_summary.csv", header, summary))

    # zero wrench: the minimum grip alone (FLRS starts from F = 0)
    for m in (3, 4, 5):
        r = solve(bounded_grasp(SEED_GRASPS[m], MIN_GRIP, None), np.zeros(6), method="flrs")
        fn = np.einsum("ij,ij->i", r.forces, SEED_GRASPS[m].normals)
        rep.say(
            f"zero wrench, seed m={m}, grip {MIN_GRIP:g} N: {r.status.value} after "
            f"{r.iterations} updates, normal forces {np.round(fn, 3).tolist()} N"
        )

    _plot_planar(out, rep, quick)
    return rep


def _plot_planar(out, rep, quick):
    """Seed-count iterations and norm(F) over the 72 wrench directions, 3-contact sphere:
    no bounds, a uniform ceiling at 1.5x the largest unbounded normal force, per-direction
    ceilings half-way between the optimum's and FLRS's largest normal force (binding and
    feasible; dX = 0.05 and 0.02 N), and the minimum grip."""
    g = SEED_GRASPS[3]
    Qs = planar_wrenches()
    ang = np.degrees(planar_angles())
    base = [solve(g, Q, method="flrs") for Q in Qs]
    fn = [np.einsum("ij,ij->i", r.forces, g.normals) for r in base]
    fmax = max(float(np.max(f)) for f in fn)
    opt = [bounded_socp(g, Q, np.zeros(3), np.full(3, np.inf))[1] for Q in Qs]
    mid = [
        0.5 * (float(np.max(f)) + float(np.max(np.einsum("ij,ij->i", o, g.normals))))
        for f, o in zip(fn, opt)
    ]
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    series = [
        ("no bounds", [g] * 72, {}, "k.-"),
        (f"ceiling 1.5 x {fmax:.2f} N", [bounded_grasp(g, None, 1.5 * fmax)] * 72, {}, "b.-"),
        ("ceiling half-way to the optimum", [bounded_grasp(g, None, h) for h in mid], {}, "r.-"),
        (
            "same, dX = 0.02 N",
            [bounded_grasp(g, None, h) for h in mid],
            {"convergence_offset": 0.02},
            "m.--",
        ),
        (f"min grip {MIN_GRIP:g} N", [bounded_grasp(g, MIN_GRIP, None)] * 72, {}, "g.-"),
    ]
    for label, grasps, opts, style in series:
        res = [solve(gb, Q, method="flrs", **opts) for gb, Q in zip(grasps, Qs)]
        its = np.array([seed_iterations(r.iterations) if r.converged else np.nan for r in res])
        norms = np.array([r.force_norm if r.converged else np.nan for r in res])
        nconv = int(np.sum([r.converged for r in res]))
        a1.plot(ang, its, style, ms=3, lw=0.8, label=f"{label} ({nconv}/72 converged)")
        a2.plot(ang, norms, style, ms=3, lw=0.8, label=label)
    a2.plot(
        ang,
        [float(np.linalg.norm(o)) for o in opt],
        ":",
        color="gray",
        lw=1.2,
        label="optimum, no bounds",
    )
    a1.set_ylabel("iterations (seed count) [-]")
    a2.set_ylabel("norm(F) [N]")
    a2.set_xlabel("wrench direction t, Q = (cos t, sin t, 0, 0, 0, 0) [deg]")
    a1.set_title("FLRS with normal force bounds, 3-contact sphere (not converged: gaps)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    a1.legend(fontsize=7)
    a2.legend(fontsize=7)
    rep.add(save_figure(fig, out / "bounds_planar.png"))
    rep.say(
        f"planar figure: uniform ceiling from the largest unbounded normal force "
        f"{fmax:.3f} N over the 72 wrenches; half-way ceilings per direction"
    )

"""The exact solver on the contact model of issue 14: force bounds and soft fingers.

For m = 2..10 contacts, random grasps (contacts on a unit sphere, normals inward with
noise, friction U(0.3, 0.9)) with the model mixed per contact: about half carry a
minimum normal force U(0, 0.3) N, 60 % a ceiling U(1.5, 4) N, 60 % torsional friction
U(0, 0.1) m; wrenches uniform in [-0.5, 0.5]^6.  Instances are drawn until ``--count``
feasible ones per m are found (feasible: ``optimal`` or Clarabel converges); the
infeasible ones met on the way are kept for the certificate floor.  Pinned to one core
(the least busy unless ``--cpu``).

Columns (per-call times in us, median / p99, Python call included):

* ``optimal`` -- :func:`flrs_core.exact.solve_optimal` on the model, cold start.
* ``plain`` -- the same call on the same grasps without the model (same contacts,
  friction and wrenches; default bounds, point contacts); ``x`` = optimal / plain.
* ``clarabel`` -- :func:`flrs_core.exact.solve_clarabel` (the full model by Clarabel:
  :func:`flrs_core.model.solve_model_clarabel`, polish and certify included).
* ``clar raw`` -- Clarabel alone on the same conic data, built beforehand: ``update(b)``
  + ``solve()`` per call; ``ratio`` = clar raw / optimal.
* ``agree`` -- the largest ``| ||(F, tau)|| - ||(F, tau)_clarabel|| | / ||(F, tau)_clarabel||``;
  ``diff`` the same for the vectors' difference, ``gap`` the largest duality gap
  ``(p(F) - g(l)) / p(F)`` of optimal's answer and dual (:func:`exact.optimality_gap`'s
  measure, torques included); ``resid`` the largest
  ``||W F + T tau - Q|| / max(||(F, tau)||, ||Q||)`` (object frame);
  ``viol`` the largest violation of a cone, bound or torsion limit relative to the same
  scale; ``fb`` fallbacks to Clarabel; ``inf`` = certified / strictly / infeasible
  instances met: certified when ``d.Q`` beats the support function of the admissible
  set (written here, independently of the kernel) with every missing ceiling at 1e8 x
  the force scale and :func:`flrs_core.exact.certificate_quality` accepts ``d``;
  strictly when it also beats it with no ceiling (exactly in the polar).

Prints the floors of issue 14 for ``optimal``, each as ``floor ...: met`` or ``floor ...:
NOT met``, and exits 0 (``--strict``: 1 when a floor is missed).  Run:
``python benchmarks/bench_model.py [--cpu N] [--count 200] [--strict]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_exact import least_busy_cpu, per_call

import flrs_core
from flrs_core import exact, model
from flrs_core.result import Status
from flrs_core.studies.common import cpu_model

FLOOR_AGREE = 1e-6  # relative, in norm, against Clarabel
FLOOR_RESIDUAL = 1e-9  # W F = Q, relative
FLOOR_VIOLATION = 1e-9  # cones, bounds, torsion, relative
FLOOR_SLOWDOWN = 2.0  # optimal with the model / without, medians
FLOOR_RATIO = 5.0  # Clarabel / optimal, medians


def model_instance(rng, m):
    """A random grasp with the model mixed per contact, its plain twin, and a wrench."""
    P = rng.normal(size=(m, 3))
    P /= np.linalg.norm(P, axis=1)[:, None]
    N = -P + 0.4 * rng.normal(size=(m, 3))
    N /= np.linalg.norm(N, axis=1)[:, None]
    mu = rng.uniform(0.3, 0.9, m)
    lo = rng.uniform(0.0, 0.3, m) * (rng.random(m) < 0.5)
    hi = np.where(rng.random(m) < 0.6, rng.uniform(1.5, 4.0, m), np.inf)
    gamma = rng.uniform(0.0, 0.1, m) * (rng.random(m) < 0.6)
    g = flrs_core.Grasp(
        P, N, mu, min_normal_force=lo, max_normal_force=hi, torsional_friction=gamma
    )
    return g, flrs_core.Grasp(P, N, mu), rng.uniform(-0.5, 0.5, 6)


def _model_wrench(g, F, tau):
    w = g.grasp_matrix @ F.reshape(-1)
    w[3:] += tau @ g.normals
    return w


def violation(g, F, tau):
    """The largest violation of any constraint [N] (cone, bounds, torsion, ceiling)."""
    worst = 0.0
    for i in range(g.m):
        f, n = F[i], g.normals[i]
        if g.engagement[i] == 0.0:
            worst = max(worst, float(np.linalg.norm(f)), abs(tau[i]))
            continue
        if g.bidirectional[i]:
            worst = max(worst, float(np.linalg.norm(f)) - g.max_normal_force[i])
            continue
        fn = float(f @ n)
        ft = float(np.linalg.norm(f - fn * n))
        worst = max(
            worst,
            ft - g.friction[i] * fn,
            g.min_normal_force[i] - fn,
            fn - g.max_normal_force[i],
            abs(tau[i]) - g.torsional_friction[i] * fn,
        )
    return worst


#: Normal forces above this multiple of the force scale count as unbounded: a certificate
#: must beat the support function of the admissible set with every missing ceiling set
#: there.  (A certificate may be off the polar of an unbounded contact by rounding; the
#: project's standard, ``exact.CERTIFICATE_TOL``, accepts it when it rules out every
#: assignment with ``||F - C||`` below force scale / 1e-9; per-contact ceilings at 1e8
#: x the force scale are the same order, and this check is written independently.)
CEILING_FACTOR = 1e8


def support(g, d, ceiling):
    """``sup d.(W F + sum_i (0, tau_i n_i))`` over the admissible set (object frame, no
    cone shift), every infinite ceiling replaced by ``ceiling`` [N]: per cone contact
    with ``y = W_i^T d`` and ``k = mu ||y_t|| + gamma |n.d_m|`` the larger of ``f_n (y_n +
    k)`` at ``f_n = lo`` and at ``hi``; a bi-directional contact ``hi ||y||``."""
    total = 0.0
    for i in range(g.m):
        if g.engagement[i] == 0.0:
            continue
        y = d[:3] + np.cross(d[3:], g.positions[i])
        hi = min(g.max_normal_force[i], ceiling)
        if g.bidirectional[i]:
            total += hi * float(np.linalg.norm(y))
            continue
        n = g.normals[i]
        yn = float(y @ n)
        k = g.friction[i] * float(np.linalg.norm(y - yn * n))
        k += g.torsional_friction[i] * abs(float(n @ d[3:]))
        total += (hi if yn + k > 0.0 else g.min_normal_force[i]) * (yn + k)
    return total


def certified(g, Q, r):
    """``(by the support function with the ceiling of CEILING_FACTOR, strictly)``."""
    if r.status is not Status.INFEASIBLE or r.certificate is None:
        return False, False
    d = np.asarray(r.certificate)
    scale = max(float(np.linalg.norm(Q)), float(np.max(g.min_normal_force)), 1e-300)
    ok = float(d @ Q) > support(g, d, CEILING_FACTOR * scale)
    return ok, ok and float(d @ Q) > support(g, d, np.inf)


def objective(g, r):
    """``1/2 sum_i ||f_i||^2 + (tau_i / gamma_i)^2`` of a result (unit weights)."""
    gam = g.torsional_friction
    s = np.where(gam > 0.0, r.torques / np.where(gam > 0.0, gam, 1.0), 0.0)
    return 0.5 * float(np.sum(np.asarray(r.forces) ** 2) + np.sum(s * s))


def clarabel_raw(g, Q):
    """Clarabel on the model's conic data (:mod:`flrs_core.model`), built beforehand;
    returns a per-call closure (``update(b)`` + ``solve()``)."""
    import clarabel
    import scipy.sparse as sp

    mod = model._model(g)
    fr = g.frame
    Qn = flrs_core.frame.to_frame(fr, Q)
    sigma = model._force_scale(g, Qn, 0.0)
    r = mod.basis.shape[1]
    A = sp.csc_matrix(np.vstack([mod.basis.T @ mod.M, mod.G]))
    b = np.concatenate([mod.basis.T @ Qn / sigma, mod.rhs(sigma, 0.0)])
    s = clarabel.DefaultSettings()
    s.verbose = False
    solver = clarabel.DefaultSolver(
        sp.identity(mod.n, format="csc"), np.zeros(mod.n), A, b, mod.cones(r), s
    )

    def call():
        solver.update(b=b)
        return solver.solve()

    return call


def scan(m, count, seed):
    """``count`` feasible instances of m contacts and the infeasible ones met, with the
    accuracy figures of every feasible one."""
    rng = np.random.default_rng([seed, m])
    feasible, infeasible = [], []
    agree = diff = resid = viol = gap = 0.0
    fallbacks = n_cert = n_strict = mismatched = n_off = n_clar_worse = 0
    drawn = 0
    while len(feasible) < count and drawn < 50 * count:
        drawn += 1
        g, plain, Q = model_instance(rng, m)
        r = exact.solve_optimal(g, Q)
        c = exact.solve_clarabel(g, Q)
        fallbacks += r.fallbacks
        if r.status is Status.CONVERGED or c.status is Status.CONVERGED:
            if not (r.status is Status.CONVERGED and c.status is Status.CONVERGED):
                mismatched += 1  # one solver finds forces, the other does not
                who = "optimal" if r.status is Status.CONVERGED else "clarabel"
                print(
                    f"  m={m}: only {who} converged (optimal: {r.status.value}, "
                    f"{r.message[:80]}; clarabel: {c.status.value}, {c.message[:80]})"
                )
                continue
            x = np.r_[r.forces.ravel(), r.torques]
            xc = np.r_[c.forces.ravel(), c.torques]
            nc = float(np.linalg.norm(xc))
            a = abs(float(np.linalg.norm(x)) - nc) / nc
            agree = max(agree, a)
            if a > FLOOR_AGREE:
                # who is off?  the objectives 1/2 ||(F, tau / gamma)||^2 (unit weights)
                n_off += 1
                n_clar_worse += objective(g, c) > objective(g, r)
            diff = max(diff, float(np.linalg.norm(x - xc)) / nc)
            data = exact.kernel_inputs(g)
            _, rel = exact._optimality(data, data.winv, 0.0, Q, r.forces, r.dual, r.torques)
            gap = max(gap, rel)
            scale = max(float(np.linalg.norm(x)), float(np.linalg.norm(Q)))
            w = _model_wrench(g, np.asarray(r.forces), np.asarray(r.torques))
            resid = max(resid, float(np.linalg.norm(w - Q)) / scale)
            viol = max(viol, violation(g, np.asarray(r.forces), np.asarray(r.torques)) / scale)
            feasible.append((g, plain, Q))
        else:
            infeasible.append((g, Q))
            ok, strict = certified(g, Q, r)
            ok = ok and exact.certificate_quality(g, Q, r.certificate)[0]
            n_cert += ok
            n_strict += strict
    acc = dict(
        agree=agree, diff=diff, resid=resid, viol=viol, gap=gap, off=n_off, worse=n_clar_worse
    )
    return feasible, infeasible, acc, fallbacks, n_cert, n_strict, mismatched


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cpu", type=int, default=None, help="core to pin to (default: least busy)")
    ap.add_argument("--count", type=int, default=200, help="feasible instances per m")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per instance (ours)")
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument(
        "--strict", action="store_true", help="exit 1 when a floor is not met (default: exit 0)"
    )
    args = ap.parse_args(argv)
    cpu = least_busy_cpu() if args.cpu is None else args.cpu
    os.sched_setaffinity(0, {cpu})
    t0 = time.perf_counter()
    g, plain, Q = model_instance(np.random.default_rng(0), 4)
    exact.solve_optimal(g, Q)
    exact.solve_optimal(plain, Q)
    load = time.perf_counter() - t0
    import clarabel
    import numba

    print(
        f"CPU: {cpu_model()} (pinned to core {cpu} of {os.cpu_count()}); python "
        f"{platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}, "
        f"clarabel {clarabel.__version__}; load average {os.getloadavg()[0]:.1f}"
    )
    print(f"kernel compile/cache load + first solves: {load:.2f} s")
    print("per-call times in us (median / p99); x = optimal / plain, ratio = clar raw / optimal")
    head = (
        f"{'m':>3} {'n':>4} {'optimal':>14} {'plain':>14} {'x':>5} {'clarabel':>16} "
        f"{'clar raw':>16} {'ratio':>6} {'agree':>8} {'diff':>8} {'gap':>8} {'resid':>8} "
        f"{'viol':>8} {'fb':>3} {'inf':>13}"
    )
    print(head)
    print("-" * len(head))
    totals = dict(agree=0.0, diff=0.0, gap=0.0, resid=0.0, viol=0.0, inf=0, cert=0, strict=0, fb=0)
    totals.update(mismatch=0, off=0, worse=0)
    slow, ratios = [], []
    for m in range(2, 11):
        feas, infs, acc, fb, cert, strict, mism = scan(m, args.count, args.seed)
        # timed alternately, instance by instance: model, plain, model, ... (same run)
        ours = np.concatenate(
            [per_call(lambda g=g, Q=Q: exact.solve_optimal(g, Q), args.repeats) for g, _, Q in feas]
        )
        base = np.concatenate(
            [per_call(lambda p=p, Q=Q: exact.solve_optimal(p, Q), args.repeats) for _, p, Q in feas]
        )
        ref = np.concatenate(
            [per_call(lambda g=g, Q=Q: exact.solve_clarabel(g, Q), 1) for g, _, Q in feas]
        )
        raw = np.concatenate([per_call(clarabel_raw(g, Q), 2) for g, _, Q in feas])
        med = {
            k: float(np.median(x)) for k, x in (("o", ours), ("p", base), ("c", ref), ("r", raw))
        }
        p99 = {
            k: float(np.percentile(x, 99))
            for k, x in (("o", ours), ("p", base), ("c", ref), ("r", raw))
        }
        x = med["o"] / med["p"]
        ratio = med["r"] / med["o"]
        slow.append(x)
        ratios.append(ratio)
        for key in ("agree", "diff", "gap", "resid", "viol"):
            totals[key] = max(totals[key], acc[key])
        totals["inf"] += len(infs)
        totals["cert"] += cert
        totals["strict"] += strict
        totals["off"] += acc["off"]
        totals["worse"] += acc["worse"]
        totals["fb"] += fb
        totals["mismatch"] += mism
        print(
            f"{m:>3} {len(feas):>4} {med['o']:>6.1f} /{p99['o']:>6.1f} "
            f"{med['p']:>6.1f} /{p99['p']:>6.1f} {x:>5.2f} {med['c']:>7.0f} /{p99['c']:>7.0f} "
            f"{med['r']:>7.0f} /{p99['r']:>7.0f} {ratio:>6.1f} {acc['agree']:>8.1e} "
            f"{acc['diff']:>8.1e} {acc['gap']:>8.1e} {acc['resid']:>8.1e} {acc['viol']:>8.1e} "
            f"{fb:>3} {cert:>4}/{strict:>4}/{len(infs):<4}"
        )
    print(
        f"instances where one solver converged and the other did not: {totals['mismatch']}; "
        f"fallbacks to Clarabel: {totals['fb']}; largest relative difference of the "
        f"vectors (F, tau) from Clarabel's: {totals['diff']:.1e} (Clarabel stops at a "
        f"duality gap of 1e-10: its variables are accurate to about its square root); "
        f"largest duality gap of optimal's answers (p - g(l)) / p: {totals['gap']:.1e}"
    )
    print(
        f"instances whose norms differ by more than {FLOOR_AGREE:g}: {totals['off']}; in "
        f"{totals['worse']} of them Clarabel's objective is the larger (optimal's answer "
        "is the lower one, with the duality gap above)"
    )
    print(
        f"infeasible: {totals['cert']} of {totals['inf']} certified (d.Q above the support "
        f"function with missing ceilings at {CEILING_FACTOR:g} x the force scale, and "
        f"exact.certificate_quality); {totals['strict']} of them also beat the support "
        "function with no ceiling at all (the others are off the polar of an unbounded "
        "contact by rounding)"
    )
    floors = [
        (
            f"agreement with Clarabel within {FLOOR_AGREE:g} relative in norm ||(F, tau)|| "
            f"(worst {totals['agree']:.1e}; converged by one solver only: {totals['mismatch']})",
            totals["agree"] <= FLOOR_AGREE and totals["mismatch"] == 0,
        ),
        (
            f"W F = Q to {FLOOR_RESIDUAL:g} (worst {totals['resid']:.1e})",
            totals["resid"] <= FLOOR_RESIDUAL,
        ),
        (
            f"every cone, bound and torsion limit within {FLOOR_VIOLATION:g} (worst "
            f"{totals['viol']:.1e})",
            totals["viol"] <= FLOOR_VIOLATION,
        ),
        (
            f"every infeasible instance certified ({totals['cert']} of {totals['inf']})",
            totals["cert"] == totals["inf"],
        ),
        (
            f"optimal median with the model <= {FLOOR_SLOWDOWN:g}x its time without "
            f"(worst m: {max(slow):.2f}x)",
            max(slow) <= FLOOR_SLOWDOWN,
        ),
        (
            f"optimal >= {FLOOR_RATIO:g}x faster than Clarabel on the model (worst m: "
            f"{min(ratios):.1f}x)",
            min(ratios) >= FLOOR_RATIO,
        ),
    ]
    missed = 0
    for text, ok in floors:
        print(f"floor {text}: {'met' if ok else 'NOT met'}")
        missed += not ok
    return 1 if (args.strict and missed) else 0


if __name__ == "__main__":
    sys.exit(main())

"""Soak test of flrs_core: random grasps and wrenches through every method, for a bounded time.

For ``--seconds`` (default 60) draws random grasps (2-6 contacts on spheres, ellipsoids,
boxes, one-sided caps and coplanar rings; a share with partial engagement and
bi-directional contacts), wrenches from 1e-3 to 1e4 N, and solves each with every
method of :data:`flrs_core.METHODS` (FLRS with default and relative offset).  Every
answer is checked independently (``tests/core/_reliability_helpers.py``: numpy
recomputation of W F - Q and of the friction margins; an LP on friction pyramids for
feasibility on every ``--lp-every``-th instance).

Prints: cases, statuses per method, invalid-but-claimed-valid results (must be 0),
auto not converged on a robustly feasible instance (must be 0), iteration caps
exceeded (must be 0), exceptions (must be 0), and solve times (median, p99, worst)
per method.  Exit status 1 if any "must be 0" count is not.

Run: ``python benchmarks/bench_flrs.py`` style, e.g.
``bash scripts/dev.sh run python benchmarks/soak_core.py --seconds 60``.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time
import traceback

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "core"))

import _reliability_helpers as H  # noqa: E402

import flrs_core  # noqa: E402
from flrs_core import Grasp, Status, solve  # noqa: E402

VARIANTS = [
    ("flrs", {}),
    ("flrs", {"relative_offset": True}),
    ("optimal", {}),
    ("clarabel", {}),
    ("auto", {}),
]


def label(method, opts):
    return method + ("+rel" if opts.get("relative_offset") else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="time budget [s] (default 60)")
    ap.add_argument("--seed", type=int, default=12345, help="first random seed")
    ap.add_argument(
        "--lp-every", type=int, default=4, help="decide feasibility by LP every n-th instance"
    )
    args = ap.parse_args(argv)

    flrs_core.warmup()
    for method, opts in VARIANTS:  # load every kernel before timing
        solve(flrs_core.SEED_GRASPS[3], np.array([1.0, 0, 0, 0, 0, 0]), method=method, **opts)

    statuses = {label(m, o): collections.Counter() for m, o in VARIANTS}
    times = {label(m, o): [] for m, o in VARIANTS}
    worst_case = {}
    invalid, auto_missed, cap_exceeded, exceptions, wrong_infeasible = [], [], [], [], []
    feasible_seen = infeasible_seen = instances = 0
    max_it = flrs_core.api.FLRS_OPTIONS["max_iterations"]
    t_end = time.monotonic() + args.seconds
    seed = args.seed
    while time.monotonic() < t_end:
        seed += 1
        rng = np.random.default_rng(seed)
        m = int(rng.integers(2, 7))
        kind = H.KINDS[int(rng.integers(len(H.KINDS)))]
        exponent = float(rng.uniform(-3.0, 4.0))
        try:
            g = H.make_grasp(
                Grasp,
                seed,
                m,
                kind,
                engagement=rng.uniform() < 0.2,
                bidirectional=rng.uniform() < 0.1,
            )
        except flrs_core.FLRSInputError:
            continue
        Q = H.make_wrench(seed, 10.0**exponent)
        instances += 1
        feas = H.feasibility(g, Q) if instances % args.lp_every == 0 else "unchecked"
        feasible_seen += feas == "feasible"
        infeasible_seen += feas == "infeasible"
        for method, opts in VARIANTS:
            name = label(method, opts)
            try:
                t0 = time.perf_counter()
                r = solve(g, Q, method=method, **opts)
                dt = time.perf_counter() - t0
            except Exception:  # noqa: BLE001 - counted and reported
                exceptions.append((seed, name, traceback.format_exc(limit=3)))
                continue
            times[name].append(dt)
            if dt >= max(times[name]):
                worst_case[name] = (dt, seed, m, kind, exponent, r.status.value, r.iterations)
            statuses[name][r.status.value] += 1
            if r.status is Status.CONVERGED:
                p = H.validity_problems(g, Q, r.forces)
                if p:
                    invalid.append((seed, name, p[0]))
            elif not r.message:
                invalid.append((seed, name, "empty message"))
            if r.method == "flrs" and r.iterations > max_it:
                cap_exceeded.append((seed, name, r.iterations))
            if feas == "feasible" and r.status is Status.INFEASIBLE:
                wrong_infeasible.append((seed, name, r.message[:100]))
            if feas == "feasible" and method == "auto" and r.status is not Status.CONVERGED:
                auto_missed.append((seed, r.status.value, r.message[:100]))

    cases = sum(sum(c.values()) for c in statuses.values())
    print(
        f"soak_core: {instances} instances, {cases} solves in {args.seconds:.0f} s "
        f"(LP-checked: {feasible_seen} robustly feasible, {infeasible_seen} robustly infeasible)"
    )
    print(
        f"{'method':<10} {'solves':>7} {'converged':>9} {'not_conv':>8} {'infeas':>7} {'failed':>6}"
        f" {'median us':>10} {'p99 us':>9} {'worst ms':>9}"
    )
    for name, c in statuses.items():
        t = np.array(times[name]) if times[name] else np.zeros(1)
        print(
            f"{name:<10} {sum(c.values()):>7} {c['converged']:>9} {c['not_converged']:>8} "
            f"{c['infeasible']:>7} {c['failed']:>6} {np.median(t) * 1e6:>10.1f} "
            f"{np.percentile(t, 99) * 1e6:>9.1f} {t.max() * 1e3:>9.3f}"
        )
    print("worst cases (time, seed, m, kind, log10|Q|, status, iterations):")
    for name, w in worst_case.items():
        print(
            f"  {name:<10} {w[0] * 1e3:.3f} ms seed={w[1]} m={w[2]} {w[3]} {w[4]:+.1f} {w[5]} "
            f"it={w[6]}"
        )
    bad = {
        "invalid but claimed valid": invalid,
        "auto not converged on feasible": auto_missed,
        "infeasible claimed on robustly feasible": wrong_infeasible,
        "iteration cap exceeded": cap_exceeded,
        "exceptions": exceptions,
    }
    for what, rows in bad.items():
        print(f"{what}: {len(rows)}")
        for row in rows[:5]:
            print("   ", row)
    return 1 if any(bad.values()) else 0


if __name__ == "__main__":
    sys.exit(main())

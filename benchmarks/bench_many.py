"""Many grasps: ``solve_many`` throughput and the cost of a new grasp (issue #15's floors).

Rows (synthetic sphere grasps of :mod:`flrs_core.datasets`, one wrench each unless said):

* ``solve_many`` exact, m = 4, one wrench per grasp: grasps/s with 1 and 2 workers
  (wall clock), and per grasp in CPU time of the process (what one core would do on
  its own: the machine's other processes lower the wall-clock rate, not this one);
* the same with the grasps ordered by their Newton iterations (hard ones together), 2
  workers against 1;
* ``solve_many`` exact, m = 4: how many rows the compiled loop hands to the Python path
  (the exact kernel did not settle them; Clarabel answers) and their share of the time;
* ``solve_many`` exact, m = 4: the mean Newton iterations a grasp (a count, which the
  machine's load does not move);
* ``solve_many`` exact, m = 4, 16 wrenches per grasp: grasp-wrench pairs/s;
* ``solve_many`` exact, m = 4, with the contact model (force bounds, soft fingers);
* a new grasp plus an exact solve, per grasp, m = 3..10: the looped public call
  ``solve(Grasp(P, N, mu), Q, method="optimal")`` (median and p99 of single calls),
  ``solve_many`` (1 worker, amortized), and Clarabel set up afresh per grasp
  (``exact.solve_clarabel`` on a new Grasp, which builds its problem each time, as in
  ``benchmarks/bench_peers.py``); the ratio is Clarabel's median over the public call's;
* ``solve_many(method="flrs")``, m = 4, one wrench per grasp: grasps/s with 1 and 2
  workers and in CPU time;
* FLRS on a new grasp (``solve(Grasp(P, N, mu), Q)``), median per grasp.

Prints each floor as ``floor ...: met`` or ``NOT met``; exits 0 (``--strict``: 1 when a
floor is not met).  A shared machine (other processes on the cores) lowers every figure.

Run: ``python benchmarks/bench_many.py [--quick] [--strict]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np

import flrs_core
from flrs_core import Grasp, solve, solve_many
from flrs_core.datasets import synthetic_grasps
from flrs_core.exact import solve_clarabel


def _best_rate(fn, count, repeats):
    """Items per second of the best of ``repeats`` runs of ``fn()`` (``count`` items each)."""
    best = min(_timed(fn) for _ in range(repeats))
    return count / best


def _timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _cpu_per_item_us(fn, count, repeats):
    """Best of ``repeats`` CPU times of this process for ``fn()``, per item [us]."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return 1e6 * best / count


def _per_call(fn, items):
    """Median and p99 time per item [us] of ``fn(item)``."""
    times = []
    for item in items:
        t0 = time.perf_counter()
        fn(item)
        times.append(time.perf_counter() - t0)
    t = 1e6 * np.array(times)
    return float(np.median(t)), float(np.percentile(t, 99))


def _per_call_us(fn, items):
    """Median time per item [us] of ``fn(item)``."""
    return _per_call(fn, items)[0]


def _flrs_many_rows(k, reps):
    """``solve_many(method="flrs")``, m = 4, one wrench per grasp: grasps/s with 1 and 2
    workers (wall clock) and in CPU time; printed as rows of their own."""
    d = synthetic_grasps(k, 4, seed=1)

    def run(workers):
        return lambda: solve_many(
            d.positions, d.normals, d.friction, d.wrenches, method="flrs", workers=workers
        )

    one = _best_rate(run(1), k, reps)
    two = _best_rate(run(2), k, reps)
    cpu = _cpu_per_item_us(run(1), k, reps)
    print()
    print("solve_many, FLRS, m = 4           | rate")
    print(f"one wrench per grasp, 1 worker    | {one:12,.0f} grasps/s")
    print(f"one wrench per grasp, 2 workers   | {two:12,.0f} grasps/s ({two / one:.2f}x)")
    print(f"one wrench per grasp, CPU time    | {1e6 / cpu:12,.0f} grasps/s ({cpu:.2f} us)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="small sizes (seconds; for tests)")
    p.add_argument("--strict", action="store_true", help="exit 1 when a floor is not met")
    args = p.parse_args(argv)
    k = 4_000 if args.quick else 100_000
    reps = 2 if args.quick else 3
    samples = 60 if args.quick else 400
    flrs_core.warmup()
    cores = flrs_core.many.default_workers()
    print(
        f"bench_many: {cores} cores available to this process, numpy {np.__version__}, "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    floors = []

    d = synthetic_grasps(k, 4, seed=1)
    one = _best_rate(
        lambda: solve_many(d.positions, d.normals, d.friction, d.wrenches, workers=1), k, reps
    )
    two = _best_rate(
        lambda: solve_many(d.positions, d.normals, d.friction, d.wrenches, workers=2), k, reps
    )
    cpu = _cpu_per_item_us(
        lambda: solve_many(d.positions, d.normals, d.friction, d.wrenches, workers=1), k, reps
    )
    r = solve_many(d.positions, d.normals, d.friction, d.wrenches, workers=1)
    # the same grasps ordered by their Newton iterations (a dataset whose hard grasps come
    # together): the threads share the blocks as they finish them
    o = np.argsort(r.iterations, kind="stable")
    ds = [np.ascontiguousarray(a[o]) for a in (d.positions, d.normals, d.friction, d.wrenches)]
    one_sorted = _best_rate(lambda: solve_many(*ds, workers=1), k, reps)
    two_sorted = _best_rate(lambda: solve_many(*ds, workers=2), k, reps)
    handed = np.flatnonzero(r.method != "optimal")
    t_handed = _timed(
        lambda: [
            solve(
                Grasp(d.positions[i], d.normals[i], d.friction[i]), d.wrenches[i], method="optimal"
            )
            for i in handed
        ]
    )
    model = dict(min_normal_force=0.05, max_normal_force=5.0, torsional_friction=0.02)
    modelled = _best_rate(
        lambda: solve_many(d.positions, d.normals, d.friction, d.wrenches, workers=1, **model),
        k,
        reps,
    )
    k16 = max(k // 16, 1)
    Q16 = np.random.default_rng(2).uniform(-1, 1, size=(k16, 16, 6))
    pairs = _best_rate(
        lambda: solve_many(d.positions[:k16], d.normals[:k16], d.friction[:k16], Q16),
        16 * k16,
        reps,
    )
    print()
    print("solve_many, exact, m = 4          | rate")
    print(f"one wrench per grasp, 1 worker    | {one:12,.0f} grasps/s")
    print(f"one wrench per grasp, 2 workers   | {two:12,.0f} grasps/s ({two / one:.2f}x)")
    print(f"one wrench per grasp, CPU time    | {1e6 / cpu:12,.0f} grasps/s ({cpu:.2f} us)")
    print(
        f"rows by difficulty, 2 workers     | {two_sorted:12,.0f} grasps/s "
        f"({two_sorted / one_sorted:.2f}x their 1 worker)"
    )
    print(
        f"rows to the Python path           | {handed.size:12,d} of {k:,} "
        f"({t_handed:.3f} s of {k / one:.3f} s, 1 worker)"
    )
    # (deterministic: the lever of the one-core rate, which the host's load moves)
    print(f"Newton iterations, mean a grasp   | {r.iterations.mean():12.2f}")
    print(f"16 wrenches per grasp, {cores} workers  | {pairs:12,.0f} pairs/s")
    print(f"bounds + soft fingers, 1 worker   | {modelled:12,.0f} grasps/s")
    floors.append(("solve_many m=4 one core >= 200,000 grasps/s", one >= 200_000))
    floors.append(("solve_many m=4 two cores >= 1.8x one core", two >= 1.8 * one))

    _flrs_many_rows(max(k // 4, 1_000), reps)

    print()
    print(
        " m | solve(Grasp()) us median  p99 | solve_many us/grasp | Clarabel us | "
        "Clarabel/solve | FLRS new grasp us"
    )
    worst_loop, worst_ratio, worst_flrs = 0.0, np.inf, 0.0
    for m in range(3, 11):
        e = synthetic_grasps(max(k // 4, samples), m, seed=m, one_sided_fraction=0.0)
        kk = e.positions.shape[0]
        many_us = 1e6 / _best_rate(
            lambda: solve_many(e.positions, e.normals, e.friction, e.wrenches, workers=1), kk, reps
        )
        rows = range(samples)
        loop_us, loop_p99 = _per_call(
            lambda i: solve(
                Grasp(e.positions[i], e.normals[i], e.friction[i]), e.wrenches[i], method="optimal"
            ),
            rows,
        )
        clar_us = _per_call_us(
            lambda i: solve_clarabel(
                Grasp(e.positions[i], e.normals[i], e.friction[i]), e.wrenches[i]
            ),
            range(min(samples, 100)),
        )
        flrs_us = _per_call_us(
            lambda i: solve(Grasp(e.positions[i], e.normals[i], e.friction[i]), e.wrenches[i]), rows
        )
        print(
            f"{m:2d} | {loop_us:21.1f} {loop_p99:5.0f} | {many_us:19.2f} | {clar_us:11.1f} | "
            f"{clar_us / loop_us:14.1f} | {flrs_us:17.1f}"
        )
        worst_loop = max(worst_loop, loop_us)
        worst_ratio = min(worst_ratio, clar_us / loop_us)
        worst_flrs = max(worst_flrs, flrs_us)
    print()
    floors.append(
        ("new grasp + exact solve, solve(Grasp()) median <= 8 us, m <= 10", worst_loop <= 8.0)
    )
    floors.append(("new grasp + exact solve >= 10x faster than Clarabel", worst_ratio >= 10.0))
    floors.append(("FLRS on a new grasp (solve) <= 20 us", worst_flrs <= 20.0))
    missed = 0
    for text, met in floors:
        print(f"floor {text}: {'met' if met else 'NOT met'}")
        missed += not met
    return 1 if (args.strict and missed) else 0


if __name__ == "__main__":
    raise SystemExit(main())

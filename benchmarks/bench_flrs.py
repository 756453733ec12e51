"""FLRS speed on the seed's studies, against a Clarabel SOCP of the same problems.

For the seed's 3-, 4- and 5-contact spheres (eq. 7.1) and the 72 planar wrenches
``Q = (cos t, sin t, 0, 0, 0, 0)``, ``t = i pi / 36``, i = 1..72, prints per grasp:

* median and p99 time of one ``flrs_core.solve(grasp, Q, method="flrs")`` call
  (Python call, validation and result object included);
* the same for a Clarabel min-norm SOCP solve of the same problem
  (``flrs_core.exact.solve_clarabel`` when that module imports, else a plain SOCP built
  here), and the ratio;
* ``solve_batch`` throughput (solves/s) in calls of 72 wrenches and of 72 x 100.

Every figure is measured in ``ROUNDS`` rounds, each over all three grasps, so that a busy
spell of this shared machine (everything runs up to ~1.6x slower for seconds) hits one
round, not one grasp: the medians are medians of the rounds' medians (p99 over every
call), the throughputs the median round's; the slowest round's figures are printed too.

Then the cost per internal-force update of ``rule_base="tuned"`` against ``"seed"``
(same run, alternating), see :func:`preset_cost`.

Floors (requirements): median FLRS <= 10 us, <= 1/10 of Clarabel, batch >= 200,000/s,
tuned/seed time per update <= 1.05.
Each is printed as ``floor ...: met`` or ``floor ...: NOT met``; a floor missed on a busy
machine is a measurement, not an error, so the exit status is 0 either way unless
``--strict`` is given (then 1 when a floor is missed).  Wrong answers are an error: the
exit status is 1 when any of the 72 wrenches does not converge, with or without
``--strict``.

Run: ``python benchmarks/bench_flrs.py [--strict] [--rounds N]`` (about 20-40 s).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import flrs_core
from flrs_core import SEED_GRASPS, solve, solve_batch

ROUNDS = 5
FLRS_REPEATS = 200  # x 72 wrenches per grasp and round
CLARABEL_REPEATS = 4  # x 72 wrenches per grasp and round
BATCH_CALLS = 80  # calls of 72 wrenches per grasp and round
BIG_BATCH = 100  # 72 x 100 wrenches in one call, once per grasp and round
FLOOR_MEDIAN_US = 10.0
FLOOR_RATIO = 10.0
FLOOR_BATCH = 200_000.0
#: rule_base="tuned" may cost no more per update than "seed" (5 % for timing noise)
FLOOR_PRESET = 1.05


from flrs_core.studies.common import cpu_model  # noqa: E402  (one definition)


def pin_one_core() -> str:
    try:
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[-1]})
        return f"pinned to cpu {cpus[-1]}"
    except (AttributeError, OSError) as exc:
        return f"not pinned ({exc})"


def planar_wrenches() -> np.ndarray:
    return np.array(
        [[math.cos(i * math.pi / 36), math.sin(i * math.pi / 36), 0, 0, 0, 0] for i in range(1, 73)]
    )


def clarabel_solver():
    """The Clarabel solve to compare with: exact.solve_clarabel, else a plain SOCP."""
    try:
        from flrs_core import exact

        exact.solve_clarabel(SEED_GRASPS[3], planar_wrenches()[0])
        return "flrs_core.exact.solve_clarabel", exact.solve_clarabel
    except Exception:  # noqa: BLE001 - the other module may be missing or broken
        pass
    import clarabel
    import scipy.sparse as sp

    def socp(grasp, Q):
        m = grasp.m
        n = 3 * m
        P = sp.identity(n, format="csc")
        q = np.zeros(n)
        rows = [grasp.grasp_matrix]
        for i in range(m):
            T = grasp.frames[i]
            block = np.zeros((3, n))
            block[0, 3 * i : 3 * i + 3] = -grasp.friction[i] * T[:, 0]
            block[1, 3 * i : 3 * i + 3] = -T[:, 1]
            block[2, 3 * i : 3 * i + 3] = -T[:, 2]
            rows.append(block)
        A = sp.csc_matrix(np.vstack(rows))
        b = np.concatenate([Q, np.zeros(3 * m)])
        cones = [clarabel.ZeroConeT(6)] + [clarabel.SecondOrderConeT(3) for _ in range(m)]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        sol = clarabel.DefaultSolver(P, q, A, b, cones, settings).solve()
        return np.asarray(sol.x).reshape(m, 3)

    return "Clarabel SOCP built in this script", socp


def time_calls(fn, grasp, wrenches, repeats) -> np.ndarray:
    out = np.empty(repeats * len(wrenches))
    k = 0
    clock = time.perf_counter_ns
    for _ in range(repeats):
        for Q in wrenches:
            t0 = clock()
            fn(grasp, Q)
            out[k] = clock() - t0
            k += 1
    return out / 1e3  # us


PRESET_REPEATS = 60  # x 72 wrenches per grasp, preset and round


def preset_cost(wrenches, rounds) -> float:
    """Cost per internal-force update, rule_base="seed" against "tuned", same run.

    Both presets run the same compiled kernel (the rule base is data); what differs is
    the number of updates.  Per grasp and preset: median time of one solve over the 72
    planar wrenches, divided by the mean (updates + 1) - the pseudoinverse start costs
    about one update.  Seed and tuned alternate within every round.  Returns the largest
    tuned/seed ratio of the per-update times.
    """
    print(
        f"{'preset':>7} | {'grasp':>5} | {'med us':>7} | {'updates':>7} | {'us/update':>9} | "
        f"{'tuned/seed':>10}"
    )
    worst = 0.0
    for m in (3, 4, 5):
        g = SEED_GRASPS[m]
        times = {"seed": [], "tuned": []}
        ups = {}
        for name in times:
            ups[name] = float(np.mean(solve_batch(g, wrenches, rule_base=name).iterations)) + 1.0
        for _ in range(rounds):
            for name in times:
                fn = lambda g, Q, name=name: solve(g, Q, rule_base=name)  # noqa: E731
                times[name].append(np.median(time_calls(fn, g, wrenches, PRESET_REPEATS)))
        per = {name: float(np.median(times[name])) / ups[name] for name in times}
        ratio = per["tuned"] / per["seed"]
        worst = max(worst, ratio)
        for name in times:
            print(
                f"{name:>7} | m={m:<3} | {float(np.median(times[name])):7.2f} | "
                f"{ups[name] - 1:7.2f} | "
                f"{per[name]:9.3f} | {ratio if name == 'tuned' else 1.0:10.2f}"
            )
    return worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 when a floor is not met (default: report it, exit 0)",
    )
    ap.add_argument(
        "--rounds",
        type=int,
        default=ROUNDS,
        help=f"measurement rounds over all grasps (default {ROUNDS})",
    )
    args = ap.parse_args(argv)
    rounds = max(1, args.rounds)
    t_start = time.perf_counter()
    pin = pin_one_core()
    warm = flrs_core.warmup()
    print(f"machine : {platform.platform()}, Python {platform.python_version()}")
    print(f"cpu     : {cpu_model()} ({os.cpu_count()} logical), {pin}")
    print(f"numba   : warmup() {warm * 1e3:.0f} ms (compile on first run, disk cache afterwards)")
    name, clarabel_fn = clarabel_solver()
    print(f"compare : {name}")
    wrenches = planar_wrenches()
    big = np.tile(wrenches, (BIG_BATCH, 1))

    header = (
        f"{'grasp':>5} | {'FLRS med us':>11} {'p99 us':>8} | {'Clarabel med us':>15} "
        f"{'p99 us':>8} | "
        f"{'ratio':>6} | {'batch72 /s':>11} {'batch7200 /s':>12} | {'conv':>5} {'max it':>6}"
    )
    print()
    print(header)
    print("-" * len(header))
    flrs_fn = lambda g, Q: solve(g, Q, method="flrs")  # noqa: E731
    grasps = (3, 4, 5)
    checked = {}
    for m in grasps:
        g = SEED_GRASPS[m]
        for Q in wrenches:  # warm-up, and check the answers
            solve(g, Q)
            clarabel_fn(g, Q)
        checked[m] = solve_batch(g, wrenches)
    runs = {m: {"flrs": [], "clarabel": [], "batch72": [], "batch_big": []} for m in grasps}
    for _ in range(rounds):
        for m in grasps:
            g, r = SEED_GRASPS[m], runs[m]
            r["flrs"].append(time_calls(flrs_fn, g, wrenches, FLRS_REPEATS))
            r["clarabel"].append(time_calls(clarabel_fn, g, wrenches, CLARABEL_REPEATS))
            t = time.perf_counter_ns()
            for _ in range(BATCH_CALLS):
                solve_batch(g, wrenches)
            r["batch72"].append(BATCH_CALLS * len(wrenches) / ((time.perf_counter_ns() - t) / 1e9))
            t = time.perf_counter_ns()
            solve_batch(g, big)
            r["batch_big"].append(big.shape[0] / ((time.perf_counter_ns() - t) / 1e9))
    slowest = []
    medians, ratios, batches, converged = [], [], [], True
    for m in grasps:
        r, res = runs[m], checked[m]
        f_med = float(np.median([np.median(x) for x in r["flrs"]]))
        f_p99 = float(np.percentile(np.concatenate(r["flrs"]), 99))
        c_med = float(np.median([np.median(x) for x in r["clarabel"]]))
        c_p99 = float(np.percentile(np.concatenate(r["clarabel"]), 99))
        batch72, batch_big = float(np.median(r["batch72"])), float(np.median(r["batch_big"]))
        ratio = c_med / f_med
        print(
            f"{m:>5} | {f_med:11.2f} {f_p99:8.2f} | {c_med:15.1f} {c_p99:8.1f} | {ratio:6.1f} | "
            f"{batch72:11.0f} {batch_big:12.0f} | {int(res.converged.sum()):>2}/72 "
            f"{int(res.iterations.max()):>6}"
        )
        slowest.append(
            f"{m} contacts: FLRS {max(np.median(x) for x in r['flrs']):.2f} us, "
            f"batch72 {min(r['batch72']):,.0f} /s"
        )
        medians.append(f_med)
        ratios.append(ratio)
        batches.append(min(batch72, batch_big))
        converged &= bool(res.converged.all())
    print(f"slowest of {rounds} rounds: " + "; ".join(slowest))
    print()
    per_update = preset_cost(wrenches, rounds)
    print()
    floors = [
        (
            f"median FLRS <= {FLOOR_MEDIAN_US:g} us",
            max(medians) <= FLOOR_MEDIAN_US,
            f"slowest grasp {max(medians):.2f} us",
        ),
        (
            f"Clarabel/FLRS >= {FLOOR_RATIO:g}",
            min(ratios) >= FLOOR_RATIO,
            f"lowest {min(ratios):.1f}",
        ),
        (
            f"batch >= {FLOOR_BATCH:,.0f} solves/s",
            min(batches) >= FLOOR_BATCH,
            f"lowest {min(batches):,.0f} /s",
        ),
        (
            f"tuned/seed time per update <= {FLOOR_PRESET:g}",
            per_update <= FLOOR_PRESET,
            f"largest {per_update:.2f}",
        ),
    ]
    for text, met, figure in floors:
        print(f"floor   : {text} at every grasp: {'met' if met else 'NOT met'} ({figure})")
    print(f"answers : all 72 wrenches converge at every grasp: {'yes' if converged else 'NO'}")
    print(f"total   : {time.perf_counter() - t_start:.1f} s")
    if not converged:
        return 1  # a wrong answer is an error, however fast
    if args.strict and not all(met for _, met, _ in floors):
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

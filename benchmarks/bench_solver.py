"""Per-call time of ``flrs_core.Solver.solve`` against ``flrs_core.solve`` (same run).

Rows, each timed call by call in ``ROUNDS`` rounds that alternate the two front doors:

* ``flrs``, ``auto`` -- the seed's 3-, 4- and 5-contact spheres (eq. 7.1) over the 72
  planar wrenches: ``solve(g, Q, method=...)`` against ``Solver(g, method).solve(Q)``.
* ``optimal`` -- feasible random grasps (m = 3, 5, 10) along a wrench that rotates
  1 mrad per step, warm-started: ``solve(g, Q, method="optimal", warm_start=previous
  result)`` against ``Solver(g, "optimal").solve(Q)`` (which holds the warm start).
* ``moving`` -- the same grasps and wrench with the whole scene turning 1 mrad per step,
  so that every solve is on new contacts (in-hand manipulation):
  ``solve(Grasp(P, N, mu), Q, method="optimal", warm_start=previous result)`` against
  ``s.update(Grasp(P, N, mu)); s.solve(Q)`` (``Solver.update`` keeps the warm start of
  contacts that moved a little).

Medians are medians of the rounds' medians, p99 over every call.  Floor: Solver.solve's
median at most ``FLOOR_RATIO`` (1.05: timing noise) times solve()'s at every row but the
moving ones (whose ratio is printed on a line of its own: ``update`` does more than
``solve()`` there, it decides whether the warm start still helps); printed
as ``floor ...: met`` or ``NOT met``, exit status 0 either way unless ``--strict``.

Run: ``python benchmarks/bench_solver.py [--rounds N] [--strict]`` (about 20 s).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import flrs_core
from flrs_core import SEED_GRASPS, Grasp, Solver, solve
from flrs_core.random_grasps import random_instances
from flrs_core.studies.common import cpu_model, planar_wrenches
from flrs_core.studies.peers import pin_one_core

ROUNDS = 5
REPEATS = 20  # x 72 wrenches (flrs, auto) per round
STEPS = 400  # warm chain length (optimal) per round
FLOOR_RATIO = 1.05


def rotating(Q0, steps) -> list[np.ndarray]:
    out = []
    for k in range(steps):
        a = 1e-3 * k
        R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])
        out.append(np.concatenate([R @ Q0[:3], R @ Q0[3:]]))
    return out


def turned(R, a) -> np.ndarray:
    """Rows of ``a`` (k, 3) turned by the rotation R (3, 3)."""
    return a @ R.T


def moving(g, Q0, steps) -> list[tuple]:
    """``(P, N, mu, Q)`` per step: grasp ``g`` and wrench ``Q0`` turned about z by 1 mrad
    a step (the same problem in a turning frame: each step's contacts are new)."""
    out = []
    for k in range(steps):
        a = 1e-3 * k
        R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])
        P, N = turned(R, g.positions), turned(R, g.normals)
        out.append((P, N, np.array(g.friction), np.concatenate([R @ Q0[:3], R @ Q0[3:]])))
    return out


def time_each(call, wrenches) -> np.ndarray:
    out = np.empty(len(wrenches))
    clock = time.perf_counter_ns
    for k, Q in enumerate(wrenches):
        t0 = clock()
        call(Q)
        out[k] = clock() - t0
    return out / 1e3  # us


def cases():
    """``(method, label, wrenches, solve() call, Solver call)`` per row."""
    out = []
    planar = planar_wrenches()
    for method in ("flrs", "auto"):
        for m in (3, 4, 5):
            g = SEED_GRASPS[m]
            s = Solver(g, method)
            out.append(
                (
                    method,
                    f"seed m={m}",
                    np.tile(planar, (REPEATS, 1)),
                    lambda Q, g=g, method=method: solve(g, Q, method=method),
                    s.solve,
                )
            )
    for m in (3, 5, 10):
        inst = next(
            i
            for i in random_instances(seed=11, m=m, count=50)
            if solve(i.grasp, i.wrench, method="optimal").converged
        )
        g = inst.grasp
        last = {"r": None}

        def front(Q, g=g, last=last):
            last["r"] = solve(g, Q, method="optimal", warm_start=last["r"])

        out.append(
            (
                "optimal",
                f"random m={m}",
                rotating(inst.wrench, STEPS),
                front,
                Solver(g, "optimal").solve,
            )
        )
        last_new = {"r": None}

        def new_front(step, last=last_new):
            P, N, mu, Q = step
            last["r"] = solve(Grasp(P, N, mu), Q, method="optimal", warm_start=last["r"])

        s = Solver(g, "optimal")

        def new_obj(step, s=s):
            P, N, mu, Q = step
            s.update(Grasp(P, N, mu))
            s.solve(Q)

        out.append(("moving", f"random m={m}", moving(g, inst.wrench, STEPS), new_front, new_obj))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=ROUNDS, help=f"rounds (default {ROUNDS})")
    ap.add_argument("--strict", action="store_true", help="exit 1 when the floor is missed")
    args = ap.parse_args(argv)
    rounds = max(1, args.rounds)
    before = pin_one_core()
    pin = "not pinned" if before is None else f"pinned to cpu {max(before)}"
    warm = flrs_core.warmup()
    print(f"machine : {platform.platform()}, Python {platform.python_version()}")
    print(
        f"cpu     : {cpu_model()} ({os.cpu_count()} logical), {pin}; load {os.getloadavg()[0]:.1f}"
    )
    print(f"numba   : warmup() {warm * 1e3:.0f} ms")
    rows = cases()
    for _, _, wrenches, front, obj in rows:  # warm-up
        for Q in wrenches[:72]:
            front(Q)
            obj(Q)
    times = [{"solve": [], "Solver": []} for _ in rows]
    for k in range(rounds):
        for (_, _, wrenches, front, obj), t in zip(rows, times):
            order = (("solve", front), ("Solver", obj))
            for name, call in order if k % 2 == 0 else order[::-1]:
                t[name].append(time_each(call, wrenches))
    header = (
        f"{'method':>8} | {'grasp':>12} | {'solve() med us':>14} {'p99':>7} | "
        f"{'Solver.solve med us':>19} {'p99':>7} | {'ratio':>5}"
    )
    print()
    print(header)
    print("-" * len(header))
    worst = 0.0
    moving_ratios: list[float] = []
    for (method, label, _, _, _), t in zip(rows, times):
        med = {n: float(np.median([np.median(x) for x in t[n]])) for n in t}
        p99 = {n: float(np.percentile(np.concatenate(t[n]), 99)) for n in t}
        ratio = med["Solver"] / med["solve"]
        if method == "moving":
            moving_ratios.append(ratio)
        else:
            worst = max(worst, ratio)
        print(
            f"{method:>8} | {label:>12} | {med['solve']:14.2f} {p99['solve']:7.2f} | "
            f"{med['Solver']:19.2f} {p99['Solver']:7.2f} | {ratio:5.2f}"
        )
    met = worst <= FLOOR_RATIO
    print()
    print(
        f"floor   : Solver.solve median <= {FLOOR_RATIO:g} x solve() at every row: "
        f"{'met' if met else 'NOT met'} (largest ratio {worst:.2f}; the moving rows apart)"
    )
    print(
        f"moving  : Solver.update + solve / solve(new Grasp, warm_start) "
        f"{min(moving_ratios):.2f}-{max(moving_ratios):.2f} (update also decides whether "
        "the warm start carries over, solve() takes the one it is given)"
    )
    return 1 if args.strict and not met else 0


if __name__ == "__main__":
    sys.exit(main())

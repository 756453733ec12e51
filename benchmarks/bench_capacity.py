"""wrench_capacity against Clarabel solving the capacity problem directly.

Instances: for m in (3, 4, 6, 8), ``--instances`` random grasps (seeded) with a ceiling
on every contact (0.5-3 N), a minimum grip on about half of them (up to 0.2 N), soft
fingers on about 70 % (gamma up to 0.1 m), friction 0.3-0.8, and a random wrench
(components uniform in [-1, 1]).  Per m it prints the median and p99 time of

* ``flrs_core.wrench_capacity(grasp, Q)`` on a grasp it has seen before (per-grasp
  tables cached: the control loop's case), and on a new grasp (first call: tables
  built);
* Clarabel on the capacity problem written here, independently of flrs_core
  (``maximize t s.t. W F + sum_i tau_i (0, n_i) = t Q, F and tau admissible``; per
  contact local coordinates, all six wrench rows, built and solved on every call);

the ratios, the share answered by the compiled kernel (the rest falls back to Clarabel
inside wrench_capacity) and the agreement (1e-6 relative plus 1e-8, or equal
infinities).  Same run,
alternating per instance.

Floor: median wrench_capacity (seen grasp) >= 5x faster than Clarabel direct, at every
m.  Printed as ``floor ...: met`` / ``NOT met``; exit 0 either way unless ``--strict``.
Wrong answers (disagreement beyond 1e-6 relative) make the exit status 1.

Run: ``python benchmarks/bench_capacity.py [--instances N] [--strict]`` (about 30 s).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

import flrs_core
from flrs_core import Grasp, wrench_capacity
from flrs_core import model as _model

MS = (3, 4, 6, 8)
FLOOR = 5.0


def random_instance(rng, m):
    P = rng.normal(size=(m, 3))
    P /= np.linalg.norm(P, axis=1)[:, None]
    N = -P + 0.3 * rng.normal(size=(m, 3))
    N /= np.linalg.norm(N, axis=1)[:, None]
    g = Grasp(
        P,
        N,
        rng.uniform(0.3, 0.8, m),
        min_normal_force=rng.uniform(0.0, 0.2, m) * (rng.random(m) < 0.5),
        max_normal_force=rng.uniform(0.5, 3.0, m),
        torsional_friction=rng.uniform(0.0, 0.1, m) * (rng.random(m) < 0.7),
    )
    return g, rng.uniform(-1.0, 1.0, 6)


def _basis(n):
    a = np.cross(n, [0.3, -0.5, 0.8] if abs(n[2]) < 0.9 else [1.0, 0.2, 0.1])
    a /= np.linalg.norm(a)
    return np.column_stack([n, a, np.cross(n, a)])


def clarabel_capacity(g, Q):
    """The capacity problem for Clarabel, built from the grasp's numbers on every call."""
    import clarabel
    import scipy.sparse as sp

    m = g.m
    n = 4 * m + 1  # per contact (fn, fa, fb, tau), then t
    Aeq = np.zeros((6, n))
    rows, rhs = [], []
    for i in range(m):
        T = _basis(g.normals[i])
        for k in range(3):
            Aeq[:3, 4 * i + k] = T[:, k]
            Aeq[3:, 4 * i + k] = np.cross(g.positions[i], T[:, k])
        Aeq[3:, 4 * i + 3] = g.normals[i]
        gam = g.torsional_friction[i]
        for coefs, b in (
            (((3, 1.0), (0, -gam)), 0.0),
            (((3, -1.0), (0, -gam)), 0.0),
            (((0, 1.0),), g.max_normal_force[i]),
            (((0, -1.0),), -g.min_normal_force[i]),
        ):
            r = np.zeros(n)
            for k, x in coefs:
                r[4 * i + k] = x
            rows.append(r)
            rhs.append(b)
    Aeq[:, -1] = -Q
    tpos = np.zeros(n)
    tpos[-1] = -1.0
    socs = []
    for i in range(m):
        blk = np.zeros((3, n))
        blk[0, 4 * i] = -g.friction[i]
        blk[1, 4 * i + 1] = -1.0
        blk[2, 4 * i + 2] = -1.0
        socs.append(blk)
    A = sp.csc_matrix(np.vstack([Aeq, tpos[None, :], np.array(rows)] + socs))
    b = np.concatenate([np.zeros(6), [0.0], rhs, np.zeros(3 * m)])
    q = np.zeros(n)
    q[-1] = -1.0
    cones = [clarabel.ZeroConeT(6), clarabel.NonnegativeConeT(1 + len(rows))]
    cones += [clarabel.SecondOrderConeT(3)] * m
    s = clarabel.DefaultSettings()
    s.verbose = False
    sol = clarabel.DefaultSolver(sp.csc_matrix((n, n)), q, A, b, cones, s).solve()
    status = str(sol.status)
    if status in ("Solved", "AlmostSolved"):
        return float(sol.x[-1])
    return {"DualInfeasible": math.inf, "PrimalInfeasible": -math.inf}.get(status, math.nan)


def kernel_answers(g, Q) -> bool:
    """Whether the compiled kernel (not the Clarabel fallback) answers this instance."""
    mod = _model._model(g)
    fr = g.frame
    Qn = _model.kern.to_frame(fr.center, fr.length, np.array(Q, dtype=np.float64))[0]
    return _model._capacity_fast(g, mod, Qn, 0.0) is not None


def agree(a, b) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= 1e-6 * abs(b) + 1e-8  # (Clarabel's own accuracy near 0: ~1e-9)


def timed(fn, *args):
    t0 = time.perf_counter_ns()
    out = fn(*args)
    return out, (time.perf_counter_ns() - t0) / 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=40, help="random grasps per m")
    ap.add_argument("--strict", action="store_true", help="exit 1 when a floor is missed")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(1996)
    g0, q0 = random_instance(rng, 4)
    wrench_capacity(g0, q0)  # load the compiled kernel
    flrs_core.solve(g0, q0, method="clarabel")
    print(f"flrs_core {flrs_core.__version__}; {args.instances} random instances per m")
    print(
        " m | ours seen med us | p99 us | ours new med us | Clarabel med us | p99 us | "
        "Clarabel/seen | Clarabel/new | kernel share | agree"
    )
    wrong = 0
    ratios = {}
    for m in MS:
        seen, new, ref_t, kernel, ok = [], [], [], 0, 0
        for _ in range(args.instances):
            g, Q = random_instance(rng, m)
            first, t_new = timed(wrench_capacity, g, Q)  # a new grasp: tables built
            ours, t_seen = timed(wrench_capacity, g, Q)
            ref, t_ref = timed(clarabel_capacity, g, Q)
            new.append(t_new)
            seen.append(t_seen)
            ref_t.append(t_ref)
            kernel += kernel_answers(g, Q)
            if agree(ours, ref) and first == ours:
                ok += 1
            else:
                wrong += 1
                print(f"   disagreement at m={m}: ours {ours!r}, Clarabel {ref!r}")
        med = {k: float(np.median(v)) for k, v in (("s", seen), ("n", new), ("r", ref_t))}
        p99 = {k: float(np.percentile(v, 99)) for k, v in (("s", seen), ("r", ref_t))}
        ratios[m] = med["r"] / med["s"]
        print(
            f"{m:2d} | {med['s']:16.0f} | {p99['s']:6.0f} | {med['n']:15.0f} | "
            f"{med['r']:15.0f} | {p99['r']:6.0f} | {ratios[m]:13.1f} | "
            f"{med['r'] / med['n']:12.1f} | {kernel / args.instances:12.0%} | "
            f"{ok}/{args.instances}"
        )
    met = all(r >= FLOOR for r in ratios.values())
    worst = min(ratios.values())
    print(
        f"floor   : median wrench_capacity >= {FLOOR:g}x faster than Clarabel direct at every "
        f"m: {'met' if met else 'NOT met'} (worst {worst:.1f}x)"
    )
    if wrong:
        print(f"ERROR: {wrong} capacities disagree with Clarabel's")
        return 1
    return 1 if args.strict and not met else 0


if __name__ == "__main__":
    sys.exit(main())

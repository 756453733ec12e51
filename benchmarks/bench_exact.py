"""Per-call time of the exact solvers: flrs_core.exact vs Clarabel and QOCO.

For m = 3..10 contacts, ~200 feasible random grasp instances each
(:mod:`flrs_core.random_grasps`), pinned to one core (the least busy one unless
``--cpu`` is given):

* ``optimal``  -- :func:`flrs_core.exact.solve_optimal`, cold start, Python call included.
* ``clarabel`` -- :func:`flrs_core.exact.solve_clarabel` (the reference wrapper: polish,
  certify, result).
* ``clar raw`` -- Clarabel alone on prebuilt matrices: a solver built once per instance,
  then ``update(b=...)`` + ``solve()`` per call (default settings; the most favourable
  way to call it).
* ``qoco raw`` -- QOCO alone likewise (``update_vector_data`` + ``solve``).
* ratio = min(clar raw, qoco raw) / optimal (medians).
* ``warm`` -- solve_optimal warm-started from the previous dual along a wrench that
  rotates 1 mrad per step, 2000 steps: the median over one run per round of the runs'
  medians (``w.max``: the slowest run's median; ``w.p99`` over every call).  A round
  runs every m once and follows each m's cold measurement, so the runs of one m are
  spread over the whole benchmark.
* ``fallbacks`` -- kernel failures answered by Clarabel among the random instances
  (feasible and infeasible) solved to pick the feasible ones.
* contacts that move every tick (m = 3, 5, 10; 60 instances): ours is
  ``flrs_core.solve(Grasp(P, N, mu), Q, method="optimal")`` from plain arrays, a new
  grasp each call; the peers set their solver up from prebuilt matrices and solve, each
  call (building their matrices is not timed: the comparison favours them).

Prints the CPU model and the project's floors, each as ``floor ...: met`` or
``floor ...: NOT met``.  A floor missed on a busy machine is a measurement, not an
error: the exit status is 0 either way, unless ``--strict`` is given (then 1 when a floor
is missed).  Run:
``python benchmarks/bench_exact.py [--cpu N] [--count 200] [--strict]``.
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

import flrs_core
from flrs_core import exact
from flrs_core.random_grasps import random_instances
from flrs_core.result import Status

FLOOR_COLD_SMALL = 10.0  # us, median, m <= 5
FLOOR_COLD_10 = 30.0  # us, median, m = 10
FLOOR_P99 = 100.0  # us, every m <= 10
FLOOR_WARM = 3.0  # us, median
FLOOR_RATIO = 5.0


from flrs_core.studies.common import cpu_model  # noqa: E402  (one definition)


def least_busy_cpu() -> int:
    """The allowed CPU with the smallest busy fraction over 0.3 s (/proc/stat)."""
    allowed = sorted(os.sched_getaffinity(0))

    def snap():
        out = {}
        for line in Path("/proc/stat").read_text().splitlines():
            if line.startswith("cpu") and line[3:4].isdigit():
                f = line.split()
                vals = list(map(int, f[1:]))
                out[int(f[0][3:])] = (sum(vals), vals[3] + vals[4])
        return out

    try:
        a = snap()
        time.sleep(0.3)
        b = snap()
    except OSError:
        return allowed[0]
    busy = {
        c: 1.0 - (b[c][1] - a[c][1]) / max(1, b[c][0] - a[c][0])
        for c in allowed
        if c in a and c in b
    }
    return min(busy, key=busy.get) if busy else allowed[0]


def per_call(fn, repeats):
    """Per-call times [us] of ``fn()`` (each call timed on its own)."""
    pc = time.perf_counter_ns
    out = np.empty(repeats)
    for k in range(repeats):
        t0 = pc()
        fn()
        out[k] = pc() - t0
    return out / 1e3


def feasible_instances(m, count, seed=2024, infeasible=None):
    """``count`` feasible instances, and ``(scanned, fallbacks)``: how many random
    instances (feasible or not) were solved to find them, and how many of those the
    kernel handed to Clarabel.  The infeasible ones met on the way (answered INFEASIBLE
    with a verified certificate) are appended to the list ``infeasible`` if given."""
    out = []
    batch = scanned = fallbacks = 0
    while len(out) < count and batch < 20:
        for inst in random_instances(seed + batch, m, 2 * count):
            r = exact.solve_optimal(inst.grasp, inst.wrench)
            scanned += 1
            fallbacks += r.fallbacks
            if r.status is Status.CONVERGED:
                out.append(inst)
                if len(out) == count:
                    break
            elif r.status is Status.INFEASIBLE and infeasible is not None:
                infeasible.append(inst)
        batch += 1
    return out, (scanned, fallbacks)


def _clarabel_data(inst):
    """Clarabel's matrices for ``inst`` (built beforehand, not timed) and its settings."""
    import clarabel

    prob = exact.clarabel_problem(inst.grasp)
    b = exact._clarabel_b(prob, inst.grasp, inst.wrench, 0.0)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    return (prob.P, np.zeros(prob.n), prob.A, b, prob.cones, settings)


def clarabel_raw(inst):
    """A Clarabel solver on prebuilt matrices, default settings; returns a per-call closure."""
    import clarabel

    data = _clarabel_data(inst)
    solver = clarabel.DefaultSolver(*data)
    b = data[3]

    def call():
        solver.update(b=b)
        return solver.solve()

    return call


def clarabel_setup(inst):
    """Clarabel set up from prebuilt matrices and solved, each call (contacts that move)."""
    import clarabel

    data = _clarabel_data(inst)

    def call():
        return clarabel.DefaultSolver(*data).solve()

    return call


def _qoco_data(inst):
    """QOCO's ``setup`` arguments for ``inst`` (built beforehand, not timed)."""
    import scipy.sparse as sp

    prob = exact.clarabel_problem(inst.grasp)
    b = exact._clarabel_b(prob, inst.grasp, inst.wrench, 0.0)
    A = prob.A.tocsr()
    r = prob.r
    G = sp.csc_matrix(A[r:])
    ncone = prob.cone_index.size
    return (
        prob.n,
        G.shape[0],
        r,
        sp.csc_matrix(prob.P),
        np.zeros(prob.n),
        sp.csc_matrix(A[:r]),
        b[:r],
        G,
        b[r:],
        0,
        ncone,
        np.full(ncone, 3, dtype=np.int32),
    )


def qoco_raw(inst):
    """A QOCO solver on prebuilt matrices (default settings); returns a per-call closure."""
    import qoco

    data = _qoco_data(inst)
    beq = data[6]
    solver = qoco.QOCO()
    solver.setup(*data, verbose=False)

    def call():
        solver.update_vector_data(b=beq)
        return solver.solve()

    return call


def qoco_setup(inst):
    """QOCO set up from prebuilt matrices and solved, each call (contacts that move)."""
    import qoco

    data = _qoco_data(inst)

    def call():
        solver = qoco.QOCO()
        solver.setup(*data, verbose=False)
        return solver.solve()

    return call


def new_grasp_solve(inst):
    """Ours when the contacts move: a new Grasp from plain arrays, then the exact solve."""
    g = inst.grasp
    P, N, mu, Q = (
        np.array(g.positions),
        np.array(g.normals),
        np.array(g.friction),
        np.array(inst.wrench),
    )
    Grasp, solve = flrs_core.Grasp, flrs_core.solve

    def call():
        return solve(Grasp(P, N, mu), Q, method="optimal")

    return call


def rotating_wrenches(Q0, steps, rng):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    out = np.empty((steps, 6))
    for k in range(steps):
        a = 1e-3 * k
        R = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K
        out[k, :3] = R @ Q0[:3]
        out[k, 3:] = R @ Q0[3:]
    return out


def warm_run(inst, steps=2000, front_door=False):
    """Per-call times [us], mean iterations and converged count of warm-started solves
    (1 mrad/step): ``exact.solve_optimal(g, Q, warm_start=previous dual)``, or with
    ``front_door`` ``flrs_core.solve(g, Q, method="optimal", warm_start=previous result)``."""
    Qs = rotating_wrenches(inst.wrench, steps, np.random.default_rng(1))
    pc = time.perf_counter_ns
    r = exact.solve_optimal(inst.grasp, Qs[0])
    times = np.empty(steps)
    its = np.empty(steps)
    ok = 0
    g = inst.grasp
    for k in range(steps):
        Q = Qs[k]
        l0 = r.dual
        if front_door:
            t0 = pc()
            r = flrs_core.solve(g, Q, method="optimal", warm_start=r)
        else:
            t0 = pc()
            r = exact.solve_optimal(g, Q, warm_start=l0)
        times[k] = pc() - t0
        its[k] = r.iterations
        ok += r.status is Status.CONVERGED
        if r.dual is None:  # answered by the fallback: restart cold next time
            r = exact.solve_optimal(g, Q)
    return times / 1e3, float(its.mean()), ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cpu", type=int, default=None, help="core to pin to (default: least busy)")
    ap.add_argument("--count", type=int, default=200, help="feasible instances per m")
    ap.add_argument("--repeats", type=int, default=5, help="timed calls per instance (ours)")
    ap.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 when a floor is not met (default: report it, exit 0)",
    )
    args = ap.parse_args(argv)

    cpu = least_busy_cpu() if args.cpu is None else args.cpu
    os.sched_setaffinity(0, {cpu})
    t_start = time.perf_counter()
    t0 = time.perf_counter()
    g0 = random_instances(0, 4, 1)[0]
    exact.solve_optimal(g0.grasp, g0.wrench)  # compile or load the numba cache
    r = exact.solve_optimal(g0.grasp, g0.wrench)
    exact.solve_optimal(g0.grasp, g0.wrench, warm_start=r.dual)
    load = time.perf_counter() - t0
    import clarabel
    import numba
    import qoco  # noqa: F401

    print(
        f"CPU: {cpu_model()} (pinned to core {cpu} of {os.cpu_count()}); python "
        f"{platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}, "
        f"clarabel {clarabel.__version__}"
    )
    print(f"kernel compile/cache load + first solves: {load:.2f} s")
    print("per-call times in us (median / p99); ratio = min(clar raw, qoco raw) / optimal")
    head = (
        f"{'m':>3} {'n':>4} {'optimal':>14} {'clarabel':>16} {'clar raw':>16} "
        f"{'qoco raw':>16} {'ratio':>6} {'warm':>6} {'w.max':>6} {'w.p99':>6} {'w.it':>5} "
        f"{'fallbacks':>10}"
    )
    rows = []
    infeasible = {m: [] for m in range(3, 11)}
    picked = {m: feasible_instances(m, args.count, infeasible=infeasible[m]) for m in range(3, 11)}
    cold = {}
    # A 2000-step warm run lasts ~4 ms; a burst of work elsewhere on this shared machine
    # (the other core may be a hyper-thread of this one) slows everything by up to
    # ~1.6x for tens of milliseconds to tens of seconds.  So every m's warm run is
    # repeated once per round, a round after each m's cold figures (8 rounds spread over
    # the whole benchmark), and the median of its runs' medians is reported.
    warm_runs = {m: [] for m in picked}
    scanned_all = fallbacks_all = 0
    for m, (insts, (scanned, fallbacks)) in picked.items():
        scanned_all += scanned
        fallbacks_all += fallbacks
        ours = np.concatenate(
            [
                per_call(lambda i=i: exact.solve_optimal(i.grasp, i.wrench), args.repeats)
                for i in insts
            ]
        )
        ref = np.concatenate(
            [per_call(lambda i=i: exact.solve_clarabel(i.grasp, i.wrench), 1) for i in insts]
        )
        craw = np.concatenate([per_call(clarabel_raw(i), 2) for i in insts])
        qraw = np.concatenate([per_call(qoco_raw(i), 2) for i in insts])
        med = {
            k: float(np.median(x)) for k, x in (("o", ours), ("c", ref), ("cr", craw), ("q", qraw))
        }
        p99 = {
            k: float(np.percentile(x, 99))
            for k, x in (("o", ours), ("c", ref), ("cr", craw), ("q", qraw))
        }
        cold[m] = (insts, med, p99, scanned, fallbacks)
        for mw, (insts_w, _) in picked.items():
            warm_runs[mw].append(warm_run(insts_w[0]))
    print(head)
    print("-" * len(head))
    for m, (insts, med, p99, scanned, fallbacks) in cold.items():
        runs = warm_runs[m]
        warm = float(np.median([np.median(t) for t, _, _ in runs]))
        wmax = float(max(np.median(t) for t, _, _ in runs))
        wp99 = float(np.percentile(np.concatenate([t for t, _, _ in runs]), 99))
        wit = runs[0][1]
        ratio = min(med["cr"], med["q"]) / med["o"]
        rows.append((m, med["o"], p99["o"], ratio, warm))
        print(
            f"{m:>3} {len(insts):>4} {med['o']:>6.2f} /{p99['o']:>6.1f} "
            f"{med['c']:>7.1f} /{p99['c']:>7.1f} {med['cr']:>7.1f} /{p99['cr']:>7.1f} "
            f"{med['q']:>7.1f} /{p99['q']:>7.1f} {ratio:>6.1f} {warm:>6.2f} {wmax:>6.2f} "
            f"{wp99:>6.1f} "
            f"{wit:>5.2f} {fallbacks:>4}/{scanned:<5}"
        )

    print(
        f"fallbacks to Clarabel: {fallbacks_all} of {scanned_all} random instances "
        f"(feasible and infeasible) solved to pick the timed ones"
    )
    # Infeasible instances: the answer is INFEASIBLE with a verified certificate.
    inf_line = []
    for m, insts in infeasible.items():
        if not insts:
            inf_line.append(f"m={m}: none met")
            continue
        t = np.concatenate(
            [per_call(lambda i=i: exact.solve_optimal(i.grasp, i.wrench), 3) for i in insts]
        )
        inf_line.append(f"m={m} ({len(insts)}): {np.median(t):.1f} / {np.percentile(t, 99):.0f}")
    print(
        "infeasible instances of the scan, cold, proved with a verified certificate, median / "
        "p99 us: " + ", ".join(inf_line)
    )
    front = []
    for m in (3, 10):
        runs = [warm_run(picked[m][0][0], front_door=True) for _ in range(3)]
        front.append(f"m={m}: {np.median([np.median(t) for t, _, _ in runs]):.2f}")
    print(
        "the warm run through flrs_core.solve(g, Q, method='optimal', warm_start=previous "
        "result), median us: " + ", ".join(front) + " (solve()'s option dispatch included)"
    )
    # Contacts that move every tick: every solve is a new grasp.  Ours: Grasp(P, N, mu)
    # from plain arrays + solve (validation, W, the kernel's tables, the cold solve).  The
    # peers: solver set-up + solve on matrices built beforehand (their build not timed).
    print(
        "contacts that move every tick (a new grasp per solve), median / p99 us: ours = "
        "flrs_core.solve(Grasp(P, N, mu), Q, method='optimal'); peers = set-up + solve "
        "on prebuilt matrices"
    )
    for m in (3, 5, 10):
        insts = picked[m][0][:60]
        t = {
            name: np.concatenate([per_call(make(i), 3) for i in insts])
            for name, make in (
                ("ours", new_grasp_solve),
                ("clarabel", clarabel_setup),
                ("qoco", qoco_setup),
            )
        }
        med = {k: float(np.median(x)) for k, x in t.items()}
        p99 = {k: float(np.percentile(x, 99)) for k, x in t.items()}
        print(
            f"  m={m:>2}: ours {med['ours']:6.1f} / {p99['ours']:6.1f}   clarabel "
            f"{med['clarabel']:6.1f} / {p99['clarabel']:6.1f}   qoco {med['qoco']:6.1f} / "
            f"{p99['qoco']:6.1f}   ratio {min(med['clarabel'], med['qoco']) / med['ours']:5.1f}"
        )
    partial = [f"m={m}: {runs[0][2]}/2000" for m, runs in warm_runs.items() if runs[0][2] < 2000]
    if partial:
        print(
            "warm runs whose rotating wrench leaves the grasp's reach (converged ticks; the "
            "others answered infeasible, which w.p99 includes): " + ", ".join(partial)
        )
    print()
    checks = [
        (
            "cold median <= 10 us for m <= 5",
            all(o <= FLOOR_COLD_SMALL for m, o, _, _, _ in rows if m <= 5),
        ),
        (
            "cold median <= 30 us for m = 10",
            all(o <= FLOOR_COLD_10 for m, o, _, _, _ in rows if m == 10),
        ),
        ("p99 <= 100 us for every m", all(p <= FLOOR_P99 for _, _, p, _, _ in rows)),
        ("warm median <= 3 us (every m)", all(w <= FLOOR_WARM for *_, w in rows)),
        (
            ">= 5x faster than min(Clarabel, QOCO) at every m",
            all(r >= FLOOR_RATIO for _, _, _, r, _ in rows),
        ),
    ]
    for text, ok in checks:
        print(f"floor {text}: {'met' if ok else 'NOT met'}")
    bad_warm = [m for m, *_, w in rows if w > FLOOR_WARM]
    if bad_warm:
        print(f"  warm median above {FLOOR_WARM} us for m = {bad_warm}")
    print(f"total {time.perf_counter() - t_start:.1f} s")
    return 1 if args.strict and not all(ok for _, ok in checks) else 0


if __name__ == "__main__":
    sys.exit(main())

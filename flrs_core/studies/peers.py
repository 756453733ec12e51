"""Beyond the seed: FLRS against other ways of computing grasp forces today.

For m = 3..10 contacts, feasible random grasps of :mod:`flrs_core.random_grasps`
("spread" family; spheres, ellipsoids, boxes; friction 0.2-1.0; random wrenches), the
time per solve (median and p99 over instances x repeats, single calls from Python, one
pinned core) of

* ``flrs`` -- ``flrs_core.solve`` (seed defaults);
* ``optimal`` -- ``exact.solve_optimal``, the exact minimum-norm optimum (dual
  semismooth Newton);
* ``clarabel`` -- ``exact.solve_clarabel``, the same SOCP by Clarabel (interior point;
  set up once per grasp, the wrench updated per call);
* ``slsqp`` -- :class:`~flrs_core.studies.baselines.NakamuraSQP` with the unshifted
  cone, analytic gradients, ``ftol`` 1e-10 (the seed's SQP approach);
* ``qoco`` -- the SOCP handed to QOCO (set up once per grasp, ``b`` updated);
* ``daqp4``, ``daqp8`` -- the friction cone replaced by an inscribed 4- or 8-sided
  pyramid, a QP solved by DAQP (set up once, equality bounds updated).  Its optimality
  gap against the exact cone optimum is reported (the pyramid is inside the cone, so the
  gap is >= 0).

Each solver's answers are checked with :func:`flrs_core.certify` (``valid``: W F = Q to
1e-9 relative and every cone to 1e-9 |F|), next to the solver's own success flag, and
compared with the exact optimum (relative norm gap).  SLSQP on the unshifted cone ends
on the cone boundary with violations up to ~1e-4 N, which strict certification rejects
(the reason the seed shifted the cone for its practical Nakamura); the pyramid QP can be
infeasible where the cone problem is not (the pyramid is smaller).  Files: ``peers.csv``,
``peers.png``. The process is pinned to one core with ``os.sched_setaffinity`` (restored
afterwards); the CPU model is printed.
"""

from __future__ import annotations

import os

import numpy as np

from .. import certify, exact, solve
from ..random_grasps import random_instances
from .baselines import NakamuraSQP, PyramidDAQP, QocoSolver
from .common import Report, cpu_model, percentile, pyplot, save_figure, time_samples, write_csv

__all__ = ["SOLVERS", "PEER_COUNTS", "PEER_SEED", "run_peers", "pin_one_core"]

SOLVERS = ("flrs", "optimal", "clarabel", "slsqp", "qoco", "daqp4", "daqp8")
PEER_COUNTS = tuple(range(3, 11))
PEER_SEED = 7


def pin_one_core():
    """Pin this process to one CPU; returns the previous affinity set (or None)."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {max(before)})
    return before


def _instances(m, n, seed):
    """The first ``n`` feasible spread instances with m contacts."""
    out = []
    for inst in random_instances(seed, m, 20 * n, one_sided_fraction=0.0):
        if exact.solve_optimal(inst.grasp, inst.wrench).converged:
            out.append(inst)
            if len(out) == n:
                break
    return out


def _callers(g):
    sqp = NakamuraSQP(g, 0.0)
    qoco = QocoSolver(g)
    d4, d8 = PyramidDAQP(g, 4), PyramidDAQP(g, 8)

    # each returns (forces, the solver's own success flag)
    def ours(fn):
        def call(Q):
            r = fn(g, Q)
            return r.forces, r.converged

        return call

    def sqp_call(Q):
        r = sqp.solve(Q)
        return r.forces, r.success

    def qoco_call(Q):
        F, status, _ = qoco.solve(Q)
        return F, status == "QOCO_SOLVED"

    def daqp_call(model):
        def call(Q):
            F, flag, _ = model.solve(Q)
            return F, flag == 1

        return call

    return {
        "flrs": ours(solve),
        "optimal": ours(exact.solve_optimal),
        "clarabel": ours(exact.solve_clarabel),
        "slsqp": sqp_call,
        "qoco": qoco_call,
        "daqp4": daqp_call(d4),
        "daqp8": daqp_call(d8),
    }


def run_peers(out, quick=False, counts=None, pin=True) -> Report:
    rep = Report("peers")
    counts = counts or ((3, 5, 7) if quick else PEER_COUNTS)
    n_inst = 3 if quick else 20
    fast, mid, slow = (20, 3, 1) if quick else (200, 20, 2)
    reps = {
        "flrs": fast,
        "optimal": fast,
        "daqp4": fast,
        "daqp8": fast,
        "clarabel": mid,
        "qoco": mid,
        "slsqp": slow,
    }
    before = pin_one_core() if pin else None
    try:
        cpu = cpu_model()
        rep.say(
            f"machine: {cpu}; pinned to CPU "
            f"{sorted(os.sched_getaffinity(0)) if pin else 'not pinned'}"
        )
        rows = []
        table = {}
        for m in counts:
            samples = {s: [] for s in SOLVERS}
            valid = {s: 0 for s in SOLVERS}
            worst = {s: np.inf for s in SOLVERS}
            claimed = {s: 0 for s in SOLVERS}
            gaps = {s: [] for s in SOLVERS}
            insts = _instances(m, n_inst, PEER_SEED)
            for inst in insts:
                g = inst.grasp
                Q = np.ascontiguousarray(inst.wrench, dtype=float)
                opt = exact.solve_optimal(g, Q).force_norm
                for s, call in _callers(g).items():
                    F, claim = call(Q)  # the answer checked below; also the warm-up call
                    claimed[s] += bool(claim)
                    ok, _, margins, _ = certify(g, Q, np.asarray(F))
                    worst[s] = min(worst[s], float(np.min(margins)))
                    if ok:
                        valid[s] += 1
                        gaps[s].append((np.linalg.norm(F) - opt) / opt)
                    samples[s].extend(time_samples(lambda: call(Q), reps[s], warmup=False) * 1e6)
            table[m] = {}
            for s in SOLVERS:
                t = np.array(samples[s])
                med, p99 = float(np.median(t)), float(np.percentile(t, 99))
                table[m][s] = med
                rows.append(
                    [
                        m,
                        s,
                        med,
                        p99,
                        len(t),
                        len(insts),
                        valid[s],
                        percentile(gaps[s], 50),
                        float(np.max(gaps[s])) if gaps[s] else np.nan,
                        worst[s],
                        claimed[s],
                    ]
                )
        write = write_csv(
            out / "peers.csv",
            [
                "m",
                "solver",
                "median_us",
                "p99_us",
                "samples",
                "instances",
                "valid",
                "rel_gap_median",
                "rel_gap_max",
                "worst_margin_N",
                "solver_success",
            ],
            rows,
        )
        rep.add(write)
        rep.say("median time per solve [us] (ratio to FLRS), p99 in peers.csv:")
        rep.say("  m " + "".join(f"{s:>17s}" for s in SOLVERS))
        for m in counts:
            base = table[m]["flrs"]
            rep.say(
                f"{m:3d} "
                + "".join(
                    f"{table[m][s]:9.1f} (x{table[m][s] / base:5.1f})"
                    if s != "flrs"
                    else f"{table[m][s]:17.1f}"
                    for s in SOLVERS
                )
            )
        by = {(r[0], r[1]): r for r in rows}
        for s in SOLVERS:
            vs = sum(by[(m, s)][6] for m in counts)
            ns = sum(by[(m, s)][5] for m in counts)
            gm = np.nanmax([by[(m, s)][8] for m in counts])
            gmed = np.nanmedian([by[(m, s)][7] for m in counts])
            wm = min(by[(m, s)][9] for m in counts)
            cl = sum(by[(m, s)][10] for m in counts)
            rep.say(
                f"  {s}: solver reports success {cl}/{ns}, certified valid {vs}/{ns} (worst "
                f"friction margin {wm:.2g} N); norm gap to the exact "
                f"optimum of the valid ones: median over m {gmed:.2%}, max {gm:.2%}"
            )
        plt = pyplot()
        fig, ax = plt.subplots(figsize=(8, 4.8))
        style = {
            "flrs": "ro-",
            "optimal": "ks-",
            "clarabel": "b^-",
            "slsqp": "cv-",
            "qoco": "mD-",
            "daqp4": "g<--",
            "daqp8": "y>--",
        }
        for s in SOLVERS:
            ax.semilogy(list(counts), [table[m][s] for m in counts], style[s], label=s)
        ax.set_xlabel("number of contacts m [-]")
        ax.set_ylabel("median wall time per solve [us]")
        ax.set_title(f"Time per solve vs m (one core: {cpu[:40]})", fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, ncol=2)
        rep.add(save_figure(fig, out / "peers.png"))
        rep.data["table"] = table
    finally:
        if before is not None:
            os.sched_setaffinity(0, before)
    return rep

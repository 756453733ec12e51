"""Which exponent n for ``weighting="analytic"`` (eq. A.7, w_ij = ((er_ij + er_ji) / 2)^n)?

Appendix A.4 only asks for a positive odd n; the trial branch of the seed's ``f_sol.m``
(``tst_flag``, ``kk = 0``) computes ``d_er / (2 + 1) * 3 / 2 = d_er / 2``, i.e. n = 1.
This script measures n = 1, 3, 5 (and the default fuzzy weighting, for reference) on

* the seed's 72 planar wrenches (eq. 7.2) on the 3-, 4- and 5-contact spheres (eq. 7.1),
  and its 72 random spatial wrenches on the 5-contact sphere (section 7.4);
* seeded random grasps (``flrs_core.random_grasps``, the instances of ``flrs-study
  general``), m = 3..10, on the instances that the exact solver finds feasible.

Per row: share of wrenches FLRS solves within its 30 updates; internal-force updates on
the solved ones (mean, p90, max; the seed counts one more); norm gap to the exact
minimum-norm forces, ``||F_FLRS|| / ||F_opt|| - 1`` (median, p90), on the instances
that *every* weighting solved, so that the columns compare the same instances.

Run: ``python benchmarks/analytic_exponent.py [--count N]`` (N random instances per m,
default 400, as `flrs-study general`; about ten seconds).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import flrs_core
from flrs_core import SEED_GRASPS, exact, solve
from flrs_core.random_grasps import random_instances
from flrs_core.studies.common import cpu_model, planar_wrenches, random_spatial_wrenches
from flrs_core.studies.general import GENERAL_SEED
from flrs_core.studies.planar import RANDOM_SEED

EXPONENTS = (1, 3, 5)
VARIANTS = [("fuzzy", {})] + [
    (f"analytic n={n}", {"weighting": "analytic", "analytic_exponent": n}) for n in EXPONENTS
]


def measure(cases):
    """cases: list of (grasp, wrench, optimal norm). Returns per variant (solved, its, gaps)."""
    out = {}
    for name, opts in VARIANTS:
        solved = np.zeros(len(cases), dtype=bool)
        its = np.full(len(cases), np.nan)
        norms = np.full(len(cases), np.nan)
        for c, (g, Q, _) in enumerate(cases):
            r = solve(g, Q, **opts)
            if r.converged:
                solved[c], its[c], norms[c] = True, r.iterations, r.force_norm
        out[name] = (solved, its, norms)
    every = np.logical_and.reduce([v[0] for v in out.values()])
    opt = np.array([c[2] for c in cases])
    rows = []
    for name, (solved, its, norms) in out.items():
        gap = norms[every] / opt[every] - 1.0
        s = its[solved]
        rows.append(
            (
                name,
                solved.sum(),
                len(cases),
                s.mean() if s.size else np.nan,
                np.percentile(s, 90) if s.size else np.nan,
                s.max() if s.size else np.nan,
                np.median(gap) if gap.size else np.nan,
                np.percentile(gap, 90) if gap.size else np.nan,
                every.sum(),
            )
        )
    return rows


def print_table(title, rows):
    print(f"\n{title}")
    print(
        f"{'weighting':<14} | {'solved':^18} | {'updates mean/p90/max':^22} | "
        f"norm gap median / p90 (instances all solved)"
    )
    for name, ok, total, mean, p90, mx, gmed, gp90, common in rows:
        print(
            f"{name:<14} | {ok:5d}/{total:<5d} {ok / total:6.1%} | {mean:8.2f} / {p90:4.0f} / "
            f"{mx:4.0f} | "
            f"{gmed:7.2%} / {gp90:7.2%} ({common})"
        )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--count",
        type=int,
        default=400,
        help="random instances per m (default 400, as flrs-study general)",
    )
    args = p.parse_args(argv)
    flrs_core.warmup()
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} logical cores; Python "
        f"{platform.python_version()}, "
        f"numpy {np.__version__}"
    )
    Qs = planar_wrenches()
    for m in (3, 4, 5):
        g = SEED_GRASPS[m]
        cases = [(g, Q, exact.solve_optimal(g, Q).force_norm) for Q in Qs]
        print_table(f"seed planar wrenches, {m}-contact sphere (72 wrenches)", measure(cases))
    g = SEED_GRASPS[5]
    cases = [
        (g, Q, exact.solve_optimal(g, Q).force_norm) for Q in random_spatial_wrenches(RANDOM_SEED)
    ]
    print_table(
        "seed random spatial wrenches, 5-contact sphere (72, as flrs-study random)", measure(cases)
    )
    cases, per_m = [], {}
    for m in range(3, 11):
        mine = []
        for inst in random_instances(GENERAL_SEED, m, args.count):
            o = exact.solve_optimal(inst.grasp, inst.wrench)
            if o.converged:
                mine.append((inst.grasp, inst.wrench, o.force_norm))
        cases += mine
        per_m[m] = measure(mine)
    print_table(
        f"random grasps m = 3..10 ({args.count} per m, seed {GENERAL_SEED}; the feasible ones)",
        measure(cases),
    )
    print("\nsolved share of the feasible random instances per m")
    print(f"{'weighting':<14} | " + " ".join(f"{f'm={m}':>6}" for m in per_m))
    for v, (name, _) in enumerate(VARIANTS):
        print(f"{name:<14} | " + " ".join(f"{per_m[m][v][1] / per_m[m][v][2]:6.1%}" for m in per_m))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

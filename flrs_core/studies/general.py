"""Beyond the seed: FLRS on general grasps.

The seed tested FLRS only on its three sphere grasps (chapter VII), where it always
converged.  This study asks how it fares on grasps it was not tuned on: seeded random
instances of :mod:`flrs_core.random_grasps` (m = 2..10 contacts on spheres, ellipsoids
and boxes, spread and one-sided placements, friction uniform in [0.2, 1.0], every wrench
component uniform in [-1, 1]), feasible and infeasible.

Per instance the exact solver (``exact.solve_optimal``) decides feasibility (CONVERGED
with certified forces, or INFEASIBLE with a verified certificate).  Reported per m:

* the share of feasible instances that FLRS solves within its cap (30 internal-force
  updates, the seed's ``n_max``), and with a cap of 300 (to tell a slow solve from a
  stall);
* why FLRS stopped on the rest (iteration cap or stall);
* FLRS iterations on the solved ones (median, p90, max; seed count = updates + 1);
* the norm gap to the exact optimum, ``(||F_FLRS|| - ||F_opt||) / ||F_opt||`` (median, p90,
  max) -- FLRS is not a minimum-norm method, and its convergence offset dX = 0.05 N
  adds to the gap;
* what ``method="auto"`` does: FLRS answers, the exact solver answers the rest
  (``fallbacks == 1``), or the result is INFEASIBLE with a certificate; and that FLRS never
  reports CONVERGED on an infeasible instance.

Files: ``general.csv`` (per m), ``general_instances.csv`` (per instance), ``general.png``
(success share and norm gap vs m).
"""

from __future__ import annotations

import numpy as np

from .. import certify, exact, solve
from ..random_grasps import random_instances
from .common import Report, percentile, pyplot, save_figure, seed_iterations, write_csv

__all__ = ["CONTACT_COUNTS", "GENERAL_SEED", "run_general"]

CONTACT_COUNTS = tuple(range(2, 11))
GENERAL_SEED = 2024


def run_general(out, quick=False, count=None, seed=GENERAL_SEED) -> Report:
    rep = Report("general")
    count = count or (40 if quick else 400)
    inst_rows, rows = [], []
    for m in CONTACT_COUNTS:
        feas = infeas = other = 0
        solved = solved300 = stalled = capped = false_conv = 0
        its, gaps, gaps_abs = [], [], []
        auto_flrs = auto_fallback = auto_infeasible = auto_other = auto_invalid = 0
        for j, inst in enumerate(random_instances(seed, m, count)):
            g, Q = inst.grasp, inst.wrench
            o = exact.solve_optimal(g, Q)
            r = solve(g, Q)
            r300 = solve(g, Q, max_iterations=300)
            a = solve(g, Q, method="auto")
            ok = o.status.value == "converged"
            bad = o.status.value == "infeasible"
            feas += ok
            infeas += bad
            other += not (ok or bad)
            if r.converged and not ok:
                false_conv += 1
            gap = np.nan
            if ok:
                if r.converged:
                    solved += 1
                    its.append(seed_iterations(r.iterations))
                    gap = (r.force_norm - o.force_norm) / max(o.force_norm, 1e-12)
                    gaps.append(gap)
                    gaps_abs.append(r.force_norm - o.force_norm)
                elif "iteration limit" in r.message:
                    capped += 1
                else:
                    stalled += 1
                solved300 += r300.converged
            if a.converged:
                valid = certify(g, Q, a.forces)[0]
                auto_invalid += not valid
                if a.fallbacks:
                    auto_fallback += 1
                else:
                    auto_flrs += 1
            elif a.status.value == "infeasible":
                auto_infeasible += 1
            else:
                auto_other += 1
            inst_rows.append(
                [
                    m,
                    j,
                    inst.shape,
                    inst.family,
                    o.status.value,
                    o.force_norm if ok else np.nan,
                    r.status.value,
                    int(seed_iterations(r.iterations)),
                    r.force_norm if r.converged else np.nan,
                    gap,
                    r.message.split(":")[0],
                    r300.status.value,
                    int(seed_iterations(r300.iterations)),
                    a.status.value,
                    a.method,
                    a.fallbacks,
                ]
            )
        share = solved / feas if feas else np.nan
        share300 = solved300 / feas if feas else np.nan
        auto_share = (auto_flrs + auto_fallback) / feas if feas else np.nan
        rows.append(
            [
                m,
                count,
                feas,
                infeas,
                other,
                solved,
                share,
                solved300,
                share300,
                capped,
                stalled,
                percentile(its, 50),
                percentile(its, 90),
                float(np.max(its)) if its else np.nan,
                percentile(gaps, 50),
                percentile(gaps, 90),
                float(np.max(gaps)) if gaps else np.nan,
                percentile(gaps_abs, 50),
                auto_flrs,
                auto_fallback,
                auto_infeasible,
                auto_other,
                auto_invalid,
                auto_share,
                false_conv,
            ]
        )
        if not feas:
            rep.say(
                f"m={m:2d}: feasible 0/{count} (random wrenches are outside the "
                f"rank-{5 if m == 2 else 6} "
                f"grasp's reach); auto: {auto_infeasible} infeasible with certificate, "
                f"{auto_other} other"
            )
            continue
        rep.say(
            f"m={m:2d}: feasible {feas}/{count}, FLRS solves {share:6.1%} (cap 300: "
            f"{share300:6.1%}; "
            f"rest: {capped} capped, {stalled} stalled), iterations med/p90/max "
            f"{percentile(its, 50):.0f}/{percentile(its, 90):.0f}/"
            f"{(max(its) if its else np.nan):.0f}, "
            f"norm gap med/p90/max {percentile(gaps, 50):.1%}/{percentile(gaps, 90):.1%}/"
            f"{(max(gaps) if gaps else np.nan):.1%}; auto: {auto_flrs} FLRS + {auto_fallback} "
            "fallback, "
            f"{auto_infeasible} infeasible, {auto_other} other"
        )
    header = [
        "m",
        "instances",
        "feasible",
        "infeasible",
        "undecided",
        "flrs_solved",
        "flrs_share",
        "flrs300_solved",
        "flrs300_share",
        "flrs_capped",
        "flrs_stalled",
        "iterations_median",
        "iterations_p90",
        "iterations_max",
        "rel_gap_median",
        "rel_gap_p90",
        "rel_gap_max",
        "abs_gap_median",
        "auto_by_flrs",
        "auto_by_fallback",
        "auto_infeasible",
        "auto_other",
        "auto_invalid",
        "auto_share_of_feasible",
        "flrs_false_converged",
    ]
    rep.add(write_csv(out / "general.csv", header, rows))
    rep.add(
        write_csv(
            out / "general_instances.csv",
            [
                "m",
                "instance",
                "shape",
                "family",
                "optimal_status",
                "norm_optimal",
                "flrs_status",
                "flrs_iterations_seed",
                "norm_flrs",
                "rel_gap",
                "flrs_stop",
                "flrs300_status",
                "flrs300_iterations_seed",
                "auto_status",
                "auto_method",
                "auto_fallbacks",
            ],
            inst_rows,
        )
    )
    A = np.array([[r[0], r[6], r[8], r[23], r[14], r[15], r[16]] for r in rows], dtype=float)
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.3))
    a1.plot(A[:, 0], 100 * A[:, 1], "ro-", label="FLRS, cap 30 (seed)")
    a1.plot(A[:, 0], 100 * A[:, 2], "ms--", label="FLRS, cap 300")
    a1.plot(A[:, 0], 100 * A[:, 3], "k^:", label='method="auto" (FLRS, then exact)')
    a1.set_xlabel("number of contacts m [-]")
    a1.set_ylabel("feasible instances solved [%]")
    a1.set_ylim(0, 105)
    a1.set_title(f"Random grasps ({count} per m): success share")
    a1.grid(alpha=0.3)
    a1.legend(fontsize=8)
    a2.plot(A[:, 0], 100 * A[:, 4], "bo-", label="median")
    a2.plot(A[:, 0], 100 * A[:, 5], "gs--", label="p90")
    a2.plot(A[:, 0], 100 * A[:, 6], "r^:", label="max")
    a2.set_yscale("log")
    a2.set_xlabel("number of contacts m [-]")
    a2.set_ylabel("(norm(F_FLRS) - norm(F_opt)) / norm(F_opt) [%]")
    a2.set_title("FLRS norm gap to the exact optimum (solved instances)")
    a2.grid(alpha=0.3, which="both")
    a2.legend(fontsize=8)
    rep.add(save_figure(fig, out / "general.png"))
    rep.data["rows"] = rows
    tot_false = sum(r[24] for r in rows)
    tot_invalid = sum(r[22] for r in rows)
    rep.say(
        f"FLRS reported CONVERGED on an infeasible instance: {tot_false} times; auto returned "
        f"invalid forces: {tot_invalid} times"
    )
    return rep

"""Seed section 7.5: sensitivity to the convergence offset (Figures 7.11, 7.12) and to
friction (Figures 7.13, 7.14), on the three-contact sphere and the 72 planar wrenches.

Convergence offset dX (section 6.1, eqs. 6.1-6.5)
    For each dX: the RMS over the 72 wrenches of ``norm(F_FLRS) - norm(F_opt)`` (Figure
    7.11, the seed's "RMS error"; F_opt the exact optimum with the unshifted cone), and the
    RMS cost per solve (Figure 7.12; iterations and wall time instead of FPOs).  Wrenches
    that FLRS does not solve within its cap of 30 are counted and left out of the RMS
    error.  The seed picked dX = 0.05 at the knee of these curves.
    Files: ``offset.csv``, ``offset.png``.

Friction mu = 0.4, 0.5, 0.6
    norm(F) vs wrench angle for FLRS and the optimum (Figure 7.13) and the cost per solve
    (Figure 7.14).  The seed reports RMS FPOs 6160, 4127, 3178; the summary prints the
    measured RMS iterations and times, and all three normalized to mu = 0.4.
    Files: ``friction.csv``, ``friction_norm.png``, ``friction_cost.png``.
"""

from __future__ import annotations

import numpy as np

from .. import SEED_GRASPS, Grasp, exact, solve
from .common import (
    Report,
    planar_angles,
    planar_wrenches,
    pyplot,
    rms,
    save_figure,
    seed_iterations,
    time_per_call,
    write_csv,
)

__all__ = ["OFFSETS", "OFFSETS_QUICK", "FRICTIONS", "SEED_RMS_FPOS", "run_offset", "run_friction"]

#: Convergence offsets dX [N] of the sweep (Figures 7.11, 7.12).
OFFSETS = (
    0.0025,
    0.005,
    0.01,
    0.02,
    0.03,
    0.04,
    0.05,
    0.06,
    0.075,
    0.1,
    0.125,
    0.15,
    0.2,
    0.25,
    0.3,
)
OFFSETS_QUICK = (0.005, 0.02, 0.05, 0.1, 0.2)
#: Friction coefficients of Figures 7.13, 7.14.
FRICTIONS = (0.4, 0.5, 0.6)
#: The seed's RMS FPOs per friction coefficient (section 7.5).
SEED_RMS_FPOS = {0.4: 6160, 0.5: 4127, 0.6: 3178}


def run_offset(out, quick=False) -> Report:
    """Figures 7.11, 7.12: RMS norm error and RMS cost vs the convergence offset dX."""
    rep = Report("offset")
    g = SEED_GRASPS[3]
    Q = planar_wrenches()
    opt = np.array([exact.solve_optimal(g, q).force_norm for q in Q])
    reps = 10 if quick else 100
    rows = []
    for dx in OFFSETS_QUICK if quick else OFFSETS:
        norms, its, times, ok = [], [], [], []
        for q in Q:
            r = solve(g, q, convergence_offset=dx)
            ok.append(r.converged)
            norms.append(r.force_norm if r.converged else np.nan)
            its.append(seed_iterations(r.iterations))
            times.append(1e6 * time_per_call(lambda: solve(g, q, convergence_offset=dx), reps))
        err = np.array(norms) - opt
        rows.append(
            [
                dx,
                rms(err),
                float(np.nanmax(err)) if np.any(np.isfinite(err)) else np.nan,
                rms(its),
                float(np.max(its)),
                rms(times),
                int(np.sum(ok)),
                len(Q),
            ]
        )
    header = [
        "dX",
        "rms_norm_error",
        "max_norm_error",
        "rms_iterations_seed",
        "max_iterations_seed",
        "rms_time_us",
        "converged",
        "wrenches",
    ]
    rep.add(write_csv(out / "offset.csv", header, rows))
    a = np.array([r[:7] for r in rows], dtype=float)
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2))
    a1.plot(a[:, 0], a[:, 1], "ro-")
    a1.axvline(0.05, color="gray", ls=":", label="seed's choice dX = 0.05")
    a1.set_xlabel("convergence offset dX [N]")
    a1.set_ylabel("RMS of norm(F_FLRS) - norm(F_opt) [N]")
    a1.set_title("Figure 7.11: RMS error, 3 contacts, 72 planar wrenches")
    a1.grid(alpha=0.3)
    a1.legend(fontsize=8)
    a2.plot(a[:, 0], a[:, 3], "bo-", label="RMS iterations (seed count)")
    a2.set_xlabel("convergence offset dX [N]")
    a2.set_ylabel("RMS iterations [-]", color="b")
    a2.axvline(0.05, color="gray", ls=":")
    a3 = a2.twinx()
    a3.plot(a[:, 0], a[:, 5], "gs--", label="RMS wall time")
    a3.set_ylabel("RMS wall time per solve [us]", color="g")
    a2.set_title("Figure 7.12: RMS cost, 3 contacts")
    h1, l1 = a2.get_legend_handles_labels()
    h2, l2 = a3.get_legend_handles_labels()
    a2.legend(h1 + h2, l1 + l2, fontsize=8)
    a2.grid(alpha=0.3)
    rep.add(save_figure(fig, out / "offset.png"))
    for r in rows:
        if r[0] in (0.005, 0.05, 0.2):
            rep.say(
                f"dX={r[0]:g}: RMS norm error {r[1]:.4f} N, RMS iterations {r[3]:.2f}, "
                f"RMS time {r[5]:.1f} us, converged {r[6]}/{r[7]}"
            )
    return rep


def run_friction(out, quick=False) -> Report:
    """Figures 7.13, 7.14: norm(F) and cost vs wrench angle for mu = 0.4, 0.5, 0.6."""
    rep = Report("friction")
    g3 = SEED_GRASPS[3]
    Q = planar_wrenches()
    theta = np.degrees(planar_angles())
    reps = 10 if quick else 200
    rows, per_mu = [], {}
    for mu in FRICTIONS:
        g = Grasp(g3.positions, g3.normals, mu)
        d = {"norm_flrs": [], "norm_opt": [], "it": [], "t": [], "t_opt": [], "ok": []}
        for b, q in enumerate(Q):
            r = solve(g, q)
            o = exact.solve_optimal(g, q)
            t = 1e6 * time_per_call(lambda: solve(g, q), reps)
            t_opt = 1e6 * time_per_call(lambda: exact.solve_optimal(g, q), reps)
            d["norm_flrs"].append(r.force_norm)
            d["norm_opt"].append(o.force_norm)
            d["it"].append(seed_iterations(r.iterations))
            d["t"].append(t)
            d["t_opt"].append(t_opt)
            d["ok"].append(r.converged)
            rows.append(
                [
                    mu,
                    b + 1,
                    float(theta[b]),
                    r.force_norm,
                    o.force_norm,
                    r.status.value,
                    int(seed_iterations(r.iterations)),
                    t,
                    t_opt,
                ]
            )
        per_mu[mu] = {k: np.array(v) for k, v in d.items()}
    rep.add(
        write_csv(
            out / "friction.csv",
            [
                "mu",
                "index",
                "theta_deg",
                "norm_flrs",
                "norm_optimal",
                "flrs_status",
                "flrs_iterations_seed",
                "t_flrs_us",
                "t_optimal_us",
            ],
            rows,
        )
    )
    plt = pyplot()
    colors = {0.4: "r", 0.5: "g", 0.6: "b"}
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for mu, d in per_mu.items():
        ax.plot(
            theta, d["norm_opt"], "-", color=colors[mu], lw=1.5, label=f"exact optimum, mu = {mu}"
        )
        ax.plot(theta, d["norm_flrs"], ".", color=colors[mu], ms=6, label=f"FLRS, mu = {mu}")
    ax.set_xlabel("wrench angle theta [deg]")
    ax.set_ylabel("norm(F) [N]")
    ax.set_title("Figure 7.13: norm(F) vs friction, 3 contacts, 72 planar wrenches")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=3)
    rep.add(save_figure(fig, out / "friction_norm.png"))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    for mu, d in per_mu.items():
        a1.plot(theta, d["it"], ".-", color=colors[mu], label=f"mu = {mu} (RMS {rms(d['it']):.2f})")
        a2.plot(
            theta, d["t"], ".-", color=colors[mu], label=f"mu = {mu} (RMS {rms(d['t']):.1f} us)"
        )
    a1.set_ylabel("FLRS iterations (seed count) [-]")
    a1.set_title("Figure 7.14: FLRS cost per solve vs friction, 3 contacts")
    a1.grid(alpha=0.3)
    a1.legend(fontsize=8)
    a2.set_xlabel("wrench angle theta [deg]")
    a2.set_ylabel("FLRS wall time per solve [us]")
    a2.grid(alpha=0.3)
    a2.legend(fontsize=8)
    rep.add(save_figure(fig, out / "friction_cost.png"))
    base_it = rms(per_mu[0.4]["it"])
    base_t = rms(per_mu[0.4]["t"])
    for mu, d in per_mu.items():
        rep.say(
            f"mu={mu}: converged {int(d['ok'].sum())}/72, RMS iterations {rms(d['it']):.2f} "
            f"(x{rms(d['it']) / base_it:.2f}), RMS time {rms(d['t']):.1f} us "
            f"(x{rms(d['t']) / base_t:.2f}); "
            f"seed RMS FPOs {SEED_RMS_FPOS[mu]} (x{SEED_RMS_FPOS[mu] / SEED_RMS_FPOS[0.4]:.2f})"
        )
    return rep

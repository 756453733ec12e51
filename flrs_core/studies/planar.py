"""Seed chapter VII: the planar wrench study (section 7.3) and random wrenches (7.4).

Planar study, Figures 7.2-7.8
-----------------------------
The 3-, 4- and 5-contact unit spheres of eq. (7.1) (``SEED_GRASPS``, mu = 0.4) under the
72 planar wrenches of eq. (7.2), ``Q = (cos t, sin t, 0, 0, 0, 0)``, ``t = i pi/36``.
Per wrench and method:

* FLRS (``flrs_core.solve``, seed defaults: dX = 0.05, extrapolated step, cap 30);
* the exact optimum, the seed's "theoretical Nakamura" (``exact.solve_optimal``,
  eqs. 2.30-2.32, unshifted cone);
* the "practical Nakamura" (section 7.2): SLSQP on ``F = W# Q + A y`` with the cone shifted
  by dX = 0.05 (:class:`~flrs_core.studies.baselines.NakamuraSQP`), once with a tight
  tolerance (``ftol`` 1e-10, the norm plotted) and once with a loose one (``ftol`` 1e-4,
  the seed's relaxed bounds in spirit); the time of both is reported;
* for three contacts, Yoshikawa-Nagai (section 2.2.3; theoretical: unshifted cone, for
  the norm; practical: dX = 0.05, for the cost).

Figures: ``planar_norm_m{3,4,5}.png`` = Figures 7.2, 7.4, 7.6 (norm(F) vs wrench angle);
``planar_cost_m{3,4,5}.png`` = Figures 7.3, 7.5, 7.7 (cost per solve vs angle: wall time
and iterations; the seed counted FPOs); ``planar_rms_cost.png`` = Figure 7.8 (RMS over the
72 wrenches vs the number of contacts).  The seed's RMS FPO ratios SQP/FLRS are 4.6, 19.7
and 81.3 (3, 4, 5 contacts); the summary prints the measured time ratios beside them.

Random study, Figures 7.9-7.10
------------------------------
The 5-contact sphere under 72 random spatial wrenches (every element uniform in [-1, 1],
seeded), sorted by the optimum's norm: ``random_norm.png`` (Figure 7.9) and
``random_cost.png`` (Figure 7.10).  Seed: RMS FPO ratio 49.8, no FLRS failure.
"""

from __future__ import annotations

import numpy as np

from .. import SEED_GRASPS, exact, solve
from .baselines import NakamuraSQP, YoshikawaSQP
from .common import (
    Report,
    planar_angles,
    planar_wrenches,
    pyplot,
    random_spatial_wrenches,
    rms,
    save_figure,
    seed_iterations,
    time_per_call,
    timed,
    write_csv,
)

__all__ = [
    "SEED_FLOP_RATIOS",
    "SEED_RANDOM_FLOP_RATIO",
    "RANDOM_SEED",
    "compare_methods",
    "run_planar",
    "run_random",
]

#: The seed's RMS FPO ratios practical Nakamura / FLRS (section 7.3) by number of contacts.
SEED_FLOP_RATIOS = {3: 4.6, 4: 19.7, 5: 81.3}
#: The seed's RMS FPO ratio for the random wrenches (section 7.4).
SEED_RANDOM_FLOP_RATIO = 49.8
#: Seed of the random spatial wrenches.
RANDOM_SEED = 1996

COLUMNS = [
    "index",
    "theta_deg",
    "norm_flrs",
    "norm_optimal",
    "norm_optimal_dx",
    "norm_sqp",
    "norm_yoshikawa",
    "flrs_status",
    "flrs_iterations_seed",
    "optimal_iterations",
    "sqp_iterations",
    "sqp_evaluations",
    "sqp_admissible",
    "sqp_loose_iterations",
    "sqp_loose_admissible",
    "t_flrs_us",
    "t_optimal_us",
    "t_sqp_us",
    "t_sqp_loose_us",
    "t_sqp_numeric_us",
    "t_yoshikawa_us",
]


def _timings(quick: bool):
    return {"flrs": 30 if quick else 300, "optimal": 30 if quick else 300, "sqp": 1 if quick else 3}


def compare_methods(
    grasp, wrenches, *, quick=False, yoshikawa=False, numeric_gradients=False, sqp_every=1
):
    """Run every method of the planar study on ``wrenches`` (k, 6); returns a dict of arrays.

    Keys as :data:`COLUMNS` (without index/theta).  Times are medians of repeated single
    calls [us] in this process; ``t_sqp_numeric_us`` is nan unless ``numeric_gradients``.
    The SLSQP-based methods run on every ``sqp_every``-th wrench only (nan elsewhere;
    the quick version uses 4).
    """
    reps = _timings(quick)
    sqp = NakamuraSQP(grasp, 0.05)
    sqp_loose = NakamuraSQP(grasp, 0.05, ftol=1e-4)
    sqp_num = NakamuraSQP(grasp, 0.05, gradients="numeric") if numeric_gradients else None
    yosh = YoshikawaSQP(grasp, 0.0) if yoshikawa else None
    yosh_dx = YoshikawaSQP(grasp, 0.05) if yoshikawa else None
    k = len(wrenches)
    out = {c: np.full(k, np.nan) for c in COLUMNS[2:]}
    out["flrs_status"] = np.empty(k, dtype=object)
    for b, Q in enumerate(np.ascontiguousarray(wrenches, dtype=float)):
        Q = np.ascontiguousarray(Q)
        r = solve(grasp, Q)
        o = exact.solve_optimal(grasp, Q)
        od = exact.solve_optimal(grasp, Q, cone_shift=0.05)
        out["norm_flrs"][b] = r.force_norm
        out["norm_optimal"][b] = o.force_norm
        out["norm_optimal_dx"][b] = od.force_norm
        out["flrs_status"][b] = r.status.value
        out["flrs_iterations_seed"][b] = seed_iterations(r.iterations)
        out["optimal_iterations"][b] = o.iterations
        out["t_flrs_us"][b] = 1e6 * time_per_call(lambda: solve(grasp, Q), reps["flrs"])
        out["t_optimal_us"][b] = 1e6 * time_per_call(
            lambda: exact.solve_optimal(grasp, Q), reps["optimal"]
        )
        if b % sqp_every:
            continue
        s, t_s = timed(lambda: sqp.solve(Q), reps["sqp"])
        sl, t_sl = timed(lambda: sqp_loose.solve(Q), reps["sqp"])
        out["norm_sqp"][b] = s.norm
        out["sqp_iterations"][b] = s.iterations
        out["sqp_evaluations"][b] = s.evaluations
        out["sqp_admissible"][b] = float(s.admissible)
        out["sqp_loose_iterations"][b] = sl.iterations
        out["sqp_loose_admissible"][b] = float(sl.admissible)
        out["t_sqp_us"][b] = 1e6 * t_s
        out["t_sqp_loose_us"][b] = 1e6 * t_sl
        if sqp_num is not None:
            out["t_sqp_numeric_us"][b] = 1e6 * timed(lambda: sqp_num.solve(Q), 1)[1]
        if yosh is not None:
            out["norm_yoshikawa"][b] = yosh.solve(Q).norm
            out["t_yoshikawa_us"][b] = 1e6 * timed(lambda: yosh_dx.solve(Q), reps["sqp"])[1]
    return out


def _rows(index, theta_deg, data):
    for b in range(len(index)):
        yield [int(index[b]), float(theta_deg[b])] + [
            data[c][b] if c == "flrs_status" else float(data[c][b]) for c in COLUMNS[2:]
        ]


def _norm_figure(x, data, title, xlabel, path, yoshikawa):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.plot(x, data["norm_optimal"], "k-", lw=2, label="theoretical Nakamura (exact optimum)")
    ok = np.isfinite(data["norm_sqp"])
    ax.plot(
        x[ok], data["norm_sqp"][ok], "b--", lw=1.5, label="practical Nakamura (SLSQP, dX = 0.05)"
    )
    ax.plot(x, data["norm_flrs"], "r.", ms=6, label="FLRS (dX = 0.05)")
    if yoshikawa:
        ok = np.isfinite(data["norm_yoshikawa"])
        ax.plot(
            x[ok], data["norm_yoshikawa"][ok], "g:", lw=2, label="Yoshikawa-Nagai (theoretical)"
        )
    ax.set_xlabel(xlabel)
    ax.set_ylabel("norm(F) [N]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def _cost_figure(x, data, title, xlabel, path, yoshikawa):
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    ok = np.isfinite(data["t_sqp_us"])
    a1.semilogy(x[ok], data["t_sqp_us"][ok], "b-", label="practical Nakamura, SLSQP ftol 1e-10")
    a1.semilogy(
        x[ok], data["t_sqp_loose_us"][ok], "c-", label="practical Nakamura, SLSQP ftol 1e-4"
    )
    if np.any(np.isfinite(data["t_sqp_numeric_us"])):
        a1.semilogy(
            x[ok],
            data["t_sqp_numeric_us"][ok],
            "b:",
            lw=1,
            label="SLSQP ftol 1e-10, numeric gradients (as the seed)",
        )
    if yoshikawa:
        a1.semilogy(
            x[ok], data["t_yoshikawa_us"][ok], "g:", label="Yoshikawa-Nagai (SLSQP, dX = 0.05)"
        )
    a1.semilogy(x, data["t_optimal_us"], "k--", label="exact optimum (solve_optimal)")
    a1.semilogy(x, data["t_flrs_us"], "r.-", label="FLRS")
    a1.set_ylabel("wall time per solve [us]")
    a1.set_title(title)
    a1.grid(alpha=0.3, which="both")
    a1.legend(fontsize=7, ncol=2)
    a2.plot(x[ok], data["sqp_iterations"][ok], "b-", label="SLSQP iterations (ftol 1e-10)")
    a2.plot(x[ok], data["sqp_loose_iterations"][ok], "c-", label="SLSQP iterations (ftol 1e-4)")
    a2.plot(x, data["flrs_iterations_seed"], "r.-", label="FLRS iterations (seed count)")
    a2.plot(x, data["optimal_iterations"], "k--", label="exact: Newton iterations")
    a2.set_xlabel(xlabel)
    a2.set_ylabel("iterations [-]")
    a2.grid(alpha=0.3)
    a2.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)


def run_planar(out, quick=False, counts=(3, 4, 5)) -> Report:
    """The planar wrench study; writes ``planar_m{m}.csv``, ``planar_rms.csv`` and PNGs."""
    rep = Report("planar")
    Q = planar_wrenches()
    theta = np.degrees(planar_angles())
    idx = np.arange(1, len(Q) + 1)
    rms_rows = []
    fig_ids = {3: ("7.2", "7.3"), 4: ("7.4", "7.5"), 5: ("7.6", "7.7")}
    for m in counts:
        g = SEED_GRASPS[m]
        data = compare_methods(
            g,
            Q,
            quick=quick,
            yoshikawa=(m == 3),
            numeric_gradients=not quick,
            sqp_every=4 if quick else 1,
        )
        rep.data[m] = data
        rep.add(write_csv(out / f"planar_m{m}.csv", COLUMNS, _rows(idx, theta, data)))
        fn, fc = fig_ids[m]
        xl = "wrench angle theta [deg]  (Q = (cos theta, sin theta, 0, 0, 0, 0))"
        rep.add(
            _norm_figure(
                theta,
                data,
                f"Figure {fn}: norm(F), {m} contacts, 72 planar wrenches",
                xl,
                out / f"planar_norm_m{m}.png",
                m == 3,
            )
        )
        rep.add(
            _cost_figure(
                theta,
                data,
                f"Figure {fc}: cost per solve, {m} contacts",
                xl,
                out / f"planar_cost_m{m}.png",
                m == 3,
            )
        )
        ratio = rms(data["t_sqp_us"]) / rms(data["t_flrs_us"])
        ratio_loose = rms(data["t_sqp_loose_us"]) / rms(data["t_flrs_us"])
        conv = int(np.sum(data["flrs_status"] == "converged"))
        gap = data["norm_flrs"] - data["norm_optimal"]
        rms_rows.append(
            [
                m,
                rms(data["t_flrs_us"]),
                rms(data["t_optimal_us"]),
                rms(data["t_sqp_us"]),
                rms(data["t_sqp_loose_us"]),
                rms(data["t_sqp_numeric_us"]),
                rms(data["t_yoshikawa_us"]),
                ratio,
                ratio_loose,
                SEED_FLOP_RATIOS[m],
                rms(data["flrs_iterations_seed"]),
                rms(data["sqp_iterations"]),
                rms(data["sqp_loose_iterations"]),
                conv,
                float(np.max(gap)),
                rms(gap),
                int(np.sum(data["sqp_admissible"] == 1.0)),
                int(np.sum(data["sqp_loose_admissible"] == 1.0)),
                int(np.sum(np.isfinite(data["sqp_iterations"]))),
            ]
        )
        rep.say(
            f"m={m}: FLRS converged {conv}/72, RMS iterations "
            f"{rms(data['flrs_iterations_seed']):.2f} "
            f"(seed count), RMS time FLRS {rms(data['t_flrs_us']):.1f} us, exact "
            f"{rms(data['t_optimal_us']):.1f} us, SLSQP {rms(data['t_sqp_us']):.0f} us "
            f"(ftol 1e-4: {rms(data['t_sqp_loose_us']):.0f} us)"
        )
        num = rms(data["t_sqp_numeric_us"]) / rms(data["t_flrs_us"])
        num_txt = f", numeric gradients {num:.0f}" if np.isfinite(num) else ""
        rep.say(
            f"      time ratio SLSQP/FLRS {ratio:.0f} (ftol 1e-4: {ratio_loose:.0f}{num_txt}) vs "
            "the seed's "
            f"FPO ratio {SEED_FLOP_RATIOS[m]}; norm gap FLRS - optimum: RMS {rms(gap):.4f} N, "
            f"max {np.max(gap):.4f} N; SLSQP admissible {rms_rows[-1][16]}/{rms_rows[-1][18]} "
            f"(ftol 1e-4: {rms_rows[-1][17]}/{rms_rows[-1][18]})"
        )
    header = [
        "m",
        "rms_t_flrs_us",
        "rms_t_optimal_us",
        "rms_t_sqp_us",
        "rms_t_sqp_loose_us",
        "rms_t_sqp_numeric_us",
        "rms_t_yoshikawa_us",
        "ratio_sqp_flrs",
        "ratio_sqp_loose_flrs",
        "seed_fpo_ratio",
        "rms_flrs_iterations_seed",
        "rms_sqp_iterations",
        "rms_sqp_loose_iterations",
        "flrs_converged",
        "max_norm_gap",
        "rms_norm_gap",
        "sqp_admissible",
        "sqp_loose_admissible",
        "sqp_runs",
    ]
    rep.add(write_csv(out / "planar_rms.csv", header, rms_rows))
    rep.add(_rms_figure(rms_rows, out / "planar_rms_cost.png"))
    return rep


def _rms_figure(rows, path):
    plt = pyplot()
    ms = [r[0] for r in rows]
    x = np.arange(len(ms))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2))
    series = [
        ("FLRS", 1, "r"),
        ("exact optimum", 2, "k"),
        ("SLSQP ftol 1e-10", 3, "b"),
        ("SLSQP ftol 1e-4", 4, "c"),
    ]
    w = 0.2
    for j, (lab, col, c) in enumerate(series):
        a1.bar(x + (j - 1.5) * w, [r[col] for r in rows], w, color=c, label=lab)
    yo = [r[6] for r in rows]
    if len(yo) and np.isfinite(yo[0]):
        a1.plot([x[0] + 2.5 * w], [yo[0]], "g*", ms=12, label="Yoshikawa-Nagai (SLSQP)")
    a1.set_yscale("log")
    a1.set_xticks(x, [f"{m} contacts" for m in ms])
    a1.set_ylabel("RMS wall time per solve [us]")
    a1.set_title("Figure 7.8: RMS cost over the 72 planar wrenches")
    a1.grid(alpha=0.3, axis="y", which="both")
    a1.legend(fontsize=8)
    a2.bar(x - 0.2, [r[10] for r in rows], 0.2, color="r", label="FLRS (seed count)")
    a2.bar(x, [r[11] for r in rows], 0.2, color="b", label="SLSQP ftol 1e-10")
    a2.bar(x + 0.2, [r[12] for r in rows], 0.2, color="c", label="SLSQP ftol 1e-4")
    a2.set_xticks(x, [f"{m} contacts" for m in ms])
    a2.set_ylabel("RMS iterations [-]")
    a2.set_title("RMS iterations; ratios: measured time vs seed FPO")
    for j, r in enumerate(rows):
        a2.annotate(
            f"time x{r[7]:.0f}\nseed FPO x{r[9]}",
            (x[j], max(r[11], r[10])),
            ha="center",
            va="bottom",
            fontsize=7,
        )
    a2.grid(alpha=0.3, axis="y")
    a2.legend(fontsize=8, loc="upper left")
    a2.set_ylim(0, 1.35 * max(max(r[11], r[10]) for r in rows))
    return save_figure(fig, path)


def run_random(out, quick=False, seed=RANDOM_SEED) -> Report:
    """Section 7.4: 72 random spatial wrenches on the 5-contact sphere (Figures 7.9, 7.10)."""
    rep = Report("random")
    Q = random_spatial_wrenches(seed)
    g = SEED_GRASPS[5]
    data = compare_methods(g, Q, quick=quick, sqp_every=4 if quick else 1)
    order = np.argsort(data["norm_optimal"], kind="stable")
    data = {k: v[order] for k, v in data.items()}
    rank = np.arange(1, len(Q) + 1)
    header = ["rank", "wrench_index"] + COLUMNS[2:] + ["q1", "q2", "q3", "q4", "q5", "q6"]
    rows = []
    for b in range(len(Q)):
        rows.append(
            [int(rank[b]), int(order[b] + 1)]
            + [data[c][b] if c == "flrs_status" else float(data[c][b]) for c in COLUMNS[2:]]
            + [float(v) for v in Q[order[b]]]
        )
    rep.add(write_csv(out / "random.csv", header, rows))
    xl = "wrench number, sorted by the optimum's norm [-]"
    rep.add(
        _norm_figure(
            rank,
            data,
            "Figure 7.9: norm(F), 5 contacts, 72 random spatial wrenches",
            xl,
            out / "random_norm.png",
            False,
        )
    )
    rep.add(
        _cost_figure(
            rank,
            data,
            "Figure 7.10: cost per solve, 5 contacts, random wrenches",
            xl,
            out / "random_cost.png",
            False,
        )
    )
    ratio = rms(data["t_sqp_us"]) / rms(data["t_flrs_us"])
    ratio_loose = rms(data["t_sqp_loose_us"]) / rms(data["t_flrs_us"])
    conv = int(np.sum(data["flrs_status"] == "converged"))
    gap = data["norm_flrs"] - data["norm_optimal"]
    rep.data["summary"] = {"ratio": ratio, "converged": conv}
    rep.say(
        f"5 contacts, 72 random wrenches (seed {seed}): FLRS converged {conv}/72 (seed: all), "
        f"RMS iterations {rms(data['flrs_iterations_seed']):.2f}, time ratio SLSQP/FLRS "
        f"{ratio:.0f} "
        f"(loose {ratio_loose:.0f}) vs seed FPO ratio {SEED_RANDOM_FLOP_RATIO}; norm gap RMS "
        f"{rms(gap):.4f} N, max {np.nanmax(gap):.4f} N"
    )
    return rep

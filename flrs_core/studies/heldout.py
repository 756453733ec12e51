"""``flrs-study tuned``: the seed's and the tuned rule base on a held-out test set.

Held-out instances: :func:`flrs_core.random_grasps.random_instances` with seed
:data:`HELDOUT_SEED` (the general study's, never seen by the search, which trains on
``tune.TRAIN_SEED``), m = 3..10, 400 per m (``--quick``: 30), the feasible ones as the
exact solver certifies them.  Four configurations: rule base ``"seed"`` / ``"tuned"``,
each with the seed's dX = 0.05 N and with ``convergence_offset="auto"``.  Per m:
converged share within 30 updates, median and p90 relative norm gap to the optimum
(converged instances), and mean updates on the instances that both rule bases (same
offset setting) converge on.  The issue's floors are checked and printed.

The grasps the tuned base still fails on are characterized in ``tuned_failures.png``:
failure share against the optimum's force ratio ``||F_opt|| / ||Q||`` (how hard the
grasp must squeeze), the grasp's smallest friction, the family (spread / one-sided), and
whether 300 updates would have been enough.

Files: ``tuned_heldout.csv``, ``tuned_heldout.png``, ``tuned_instances.csv``,
``tuned_failures.png``.
"""

from __future__ import annotations

import numpy as np

from .. import exact, solve
from ..random_grasps import random_instances
from .common import Report, percentile, pyplot, save_figure, write_csv

__all__ = ["HELDOUT_SEED", "CONFIGS", "run_heldout"]

HELDOUT_SEED = 2024
CONTACT_COUNTS = tuple(range(3, 11))
CONFIGS = {
    "seed": {"rule_base": "seed"},
    "seed+auto": {"rule_base": "seed", "convergence_offset": "auto"},
    "tuned": {"rule_base": "tuned"},
    "tuned+auto": {"rule_base": "tuned", "convergence_offset": "auto"},
}


def run_heldout(out, quick=False, count=None, seed=HELDOUT_SEED) -> Report:
    rep = Report("tuned")
    count = count or (30 if quick else 400)
    inst_rows, rows = [], []
    per = {c: {"conv": [], "gap": [], "its": []} for c in CONFIGS}
    feat = {"m": [], "ratio": [], "mu_min": [], "family": [], "tuned300": []}
    for m in CONTACT_COUNTS:
        res = {c: [] for c in CONFIGS}
        for j, inst in enumerate(random_instances(seed, m, count)):
            g, Q = inst.grasp, inst.wrench
            o = exact.solve_optimal(g, Q)
            if o.status.value != "converged":
                continue
            no = o.force_norm
            line = [
                m,
                j,
                inst.shape,
                inst.family,
                float(np.min(g.friction)),
                no / np.linalg.norm(Q),
            ]
            for c, opts in CONFIGS.items():
                r = solve(g, Q, **opts)
                gap = (r.force_norm - no) / max(no, 1e-12) if r.converged else np.nan
                res[c].append((r.converged, gap, r.iterations))
                line += [int(r.converged), gap, r.iterations]
            t300 = solve(g, Q, rule_base="tuned", max_iterations=300).converged
            feat["m"].append(m)
            feat["ratio"].append(line[5])
            feat["mu_min"].append(line[4])
            feat["family"].append(inst.family)
            feat["tuned300"].append(bool(t300))
            inst_rows.append(line + [int(t300)])
        n = len(res["seed"])
        row = [m, count, n]
        for c in CONFIGS:
            conv = np.array([x[0] for x in res[c]], bool)
            gaps = np.array([x[1] for x in res[c]])
            per[c]["conv"] += conv.tolist()
            per[c]["gap"] += gaps[conv].tolist()
            row += [conv.mean() if n else np.nan, percentile(gaps, 50), percentile(gaps, 90)]
        for a, b in (("seed", "tuned"), ("seed+auto", "tuned+auto")):
            both = np.array([x[0] and y[0] for x, y in zip(res[a], res[b])], bool)
            ia = np.array([x[2] for x in res[a]], float)[both]
            ib = np.array([x[2] for x in res[b]], float)[both]
            per[a]["its"] += ia.tolist()
            per[b]["its"] += ib.tolist()
            row += [
                int(both.sum()),
                ia.mean() if both.any() else np.nan,
                ib.mean() if both.any() else np.nan,
            ]
        rows.append(row)
        rep.say(
            f"m={m:2d} ({n} feasible): share "
            + ", ".join(f"{c} {row[3 + 3 * k]:.1%}" for k, c in enumerate(CONFIGS))
            + "; median gap "
            + ", ".join(f"{c} {row[4 + 3 * k]:.1%}" for k, c in enumerate(CONFIGS))
            + f"; updates on both-converged seed/tuned {row[16]:.2f}/{row[17]:.2f}, "
            f"with auto {row[19]:.2f}/{row[20]:.2f}"
        )
    header = ["m", "instances", "feasible"]
    for c in CONFIGS:
        header += [f"{c}_share", f"{c}_gap_median", f"{c}_gap_p90"]
    header += [
        "both_n",
        "seed_its_both",
        "tuned_its_both",
        "both_auto_n",
        "seed_auto_its_both",
        "tuned_auto_its_both",
    ]
    rep.add(write_csv(out / "tuned_heldout.csv", header, rows))
    ih = ["m", "instance", "shape", "family", "mu_min", "opt_norm_over_Q"]
    for c in CONFIGS:
        ih += [f"{c}_converged", f"{c}_gap", f"{c}_updates"]
    rep.add(write_csv(out / "tuned_instances.csv", ih + ["tuned_converged_cap300"], inst_rows))
    summary = {}
    for c in CONFIGS:
        summary[c] = (
            float(np.mean(per[c]["conv"])),
            percentile(per[c]["gap"], 50),
            float(np.mean(per[c]["its"])) if per[c]["its"] else np.nan,
        )
        rep.say(
            f"all m, {c:10s}: converged {summary[c][0]:.1%}, median gap {summary[c][1]:.1%}, "
            f"mean updates on both-converged {summary[c][2]:.2f}"
        )
    t = summary["tuned"]
    rep.say(
        f"floors (tuned, dX 0.05): share >= 95 %: {'met' if t[0] >= 0.95 else 'NOT met'} "
        f"({t[0]:.1%}); "
        f"median gap <= 3 %: {'met' if t[1] <= 0.03 else 'NOT met'} ({t[1]:.1%}); mean updates <= "
        "seed's "
        f"on both-converged: {'met' if t[2] <= summary['seed'][2] else 'NOT met'} "
        f"({t[2]:.2f} vs {summary['seed'][2]:.2f})"
    )
    rep.data.update(rows=rows, summary=summary)
    _plot(out, rep, np.array(rows, float))
    _plot_failures(out, rep, feat, np.array(per["tuned"]["conv"], bool))
    return rep


def _plot(out, rep, A):
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3))
    styles = {"seed": "ro-", "seed+auto": "r^--", "tuned": "bo-", "tuned+auto": "b^--"}
    for k, c in enumerate(CONFIGS):
        axes[0].plot(A[:, 0], 100 * A[:, 3 + 3 * k], styles[c], label=c)
        axes[1].plot(A[:, 0], 100 * A[:, 4 + 3 * k], styles[c], label=f"{c} median")
    axes[0].axhline(95, color="k", ls=":", lw=1, label="floor 95 %")
    axes[0].set_ylabel("converged within 30 updates [% of feasible]")
    axes[0].set_ylim(0, 105)
    axes[1].axhline(3, color="k", ls=":", lw=1, label="floor 3 %")
    axes[1].set_ylabel("median norm gap to the optimum [%]")
    axes[2].plot(A[:, 0], A[:, 16], "ro-", label="seed (both converge)")
    axes[2].plot(A[:, 0], A[:, 17], "bo-", label="tuned (both converge)")
    axes[2].plot(A[:, 0], A[:, 19], "r^--", label="seed+auto (both)")
    axes[2].plot(A[:, 0], A[:, 20], "b^--", label="tuned+auto (both)")
    axes[2].set_ylabel("mean updates")
    for ax in axes:
        ax.set_xlabel("number of contacts m")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Held-out random grasps (seed 2024): seed vs tuned rule base", fontsize=10)
    rep.add(save_figure(fig, out / "tuned_heldout.png"))


def _binned_share(x, fail, edges):
    idx = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
    return np.array(
        [fail[idx == k].mean() if np.any(idx == k) else np.nan for k in range(len(edges) - 1)]
    ), np.array([np.sum(idx == k) for k in range(len(edges) - 1)])


def _plot_failures(out, rep, feat, conv):
    fail = ~conv
    plt = pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.0))
    ratio = np.array(feat["ratio"])
    edges = np.quantile(ratio, np.linspace(0, 1, 9))
    share, n = _binned_share(ratio, fail, edges)
    mid = 0.5 * (edges[1:] + edges[:-1])
    axes[0].plot(mid, 100 * share, "bo-")
    axes[0].set_xscale("log")
    axes[0].set_xlabel("||F_opt|| / ||Q|| (octiles)")
    mu = np.array(feat["mu_min"])
    e2 = np.linspace(0.2, 1.0, 9)
    s2, _ = _binned_share(mu, fail, e2)
    axes[1].plot(0.5 * (e2[1:] + e2[:-1]), 100 * s2, "bo-")
    axes[1].set_xlabel("smallest contact friction of the grasp")
    ms = np.array(feat["m"])
    fam = np.array(feat["family"])
    for f, st in (("spread", "bo-"), ("one-sided", "rs--")):
        axes[2].plot(
            list(range(3, 11)),
            [
                100 * fail[(ms == m) & (fam == f)].mean()
                if np.any((ms == m) & (fam == f))
                else np.nan
                for m in range(3, 11)
            ],
            st,
            label=f,
        )
    axes[2].set_xlabel("number of contacts m")
    axes[2].legend(fontsize=8)
    t300 = np.array(feat["tuned300"], bool)
    axes[3].bar(
        ["converge by 300", "not by 300"],
        [np.sum(fail & t300), np.sum(fail & ~t300)],
        color=["g", "r"],
    )
    axes[3].set_ylabel("tuned failures (count)")
    for ax in axes[:3]:
        ax.set_ylabel("tuned: not converged within 30 [%]")
        ax.grid(alpha=0.3)
    fig.suptitle("Where the tuned rule base still fails (held-out, dX = 0.05)", fontsize=10)
    rep.add(save_figure(fig, out / "tuned_failures.png"))
    lo, hi = share[0], share[-1]

    def mean(x):
        return float(x.mean()) if x.size else float("nan")

    rep.say(
        f"tuned failures: {fail.sum()} of {fail.size}; failure share {lo:.0%} in the lowest "
        "octile of "
        f"||F_opt||/||Q|| and {hi:.0%} in the highest; one-sided "
        f"{mean(fail[fam == 'one-sided']):.0%} vs "
        f"spread {mean(fail[fam == 'spread']):.0%}; {np.sum(fail & t300)} of them converge within "
        "300 updates"
    )
    rep.data["failures"] = {
        "octile_share": share.tolist(),
        "octile_edges": edges.tolist(),
        "one_sided": mean(fail[fam == "one-sided"]),
        "spread": mean(fail[fam == "spread"]),
        "count": int(fail.sum()),
        "of": int(fail.size),
        "by_300": int(np.sum(fail & t300)),
    }

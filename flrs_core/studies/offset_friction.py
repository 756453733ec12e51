"""``flrs-study offset-friction``: the convergence offset dX against friction (seed 8.2).

The seed leaves open "the functional dependence of the convergence offset parameter with
change in contact friction".  For every mu of :data:`FRICTIONS` (0.1 .. 1.5) and every dX
of :data:`OFFSETS`, FLRS runs on

* the seed's 3-, 4- and 5-contact spheres (eq. 7.1) with friction mu, 72 planar
  wrenches each (eq. 7.2), and
* random grasps (:func:`flrs_core.random_grasps.random_instances`, seed
  :data:`OFFSET_SEED`, m = 3..10) with every contact's friction set to mu,

on the instances the exact solver certifies feasible (for this mu).  Per (mu, dX) and
set it records the converged share within 30 updates, the *cost* = mean updates with a
failure counted as ``CAP + 1`` (so the cost charges non-convergence), and the median
relative norm gap to the optimum over the converged instances.

The best offset ``dX*(mu)`` minimizes the summed cost of the two sets subject to the
norm-gap bound :data:`GAP_BOUND`: the median gap may exceed the gap of the smallest
offset tried by at most ``GAP_BOUND`` (absolute, per set; dX -> 0 is the norm FLRS
reaches without a convergence cone, so the bound limits what the offset adds).  A law
``dX(mu) = a mu^b`` is fitted to ``dX*`` by least squares in log-log, clipped to the grid;
both with absolute dX [N] and with ``relative_offset=True`` (dX as a fraction of
``||Q||``), for each rule-base preset.  The laws go to ``offset_law.json`` in the output
directory in the format of ``flrs_core/data/convergence_offset_law.json``.
"""

from __future__ import annotations

import json
import math

import numpy as np

from .. import SEED_GRASPS, Grasp, exact, solve
from ..random_grasps import random_instances
from .common import Report, planar_wrenches, pyplot, save_figure, write_csv

__all__ = [
    "FRICTIONS",
    "OFFSETS",
    "OFFSET_SEED",
    "GAP_BOUND",
    "run_offset_friction",
    "fit_power_law",
]

FRICTIONS = tuple(np.round(np.arange(0.1, 1.501, 0.1), 2).tolist())
OFFSETS = (0.002, 0.005, 0.01, 0.02, 0.03, 0.05, 0.07, 0.1, 0.15, 0.2, 0.3)
OFFSET_SEED = 91
GAP_BOUND = 0.05
CAP = 30
RULE_BASES = ("seed", "tuned")


def _cases(mu: float, count: int, quick: bool):
    """(set name, grasp, wrench, optimal norm) of the feasible instances at friction mu."""
    out = []
    Q72 = planar_wrenches()
    step = 4 if quick else 1
    for m in (3, 4, 5):
        base = SEED_GRASPS[m]
        g = Grasp(base.positions, base.normals, mu)
        for Q in Q72[::step]:
            o = exact.solve_optimal(g, Q)
            if o.status.value == "converged":
                out.append(("spheres", g, np.ascontiguousarray(Q), o.force_norm))
    for m in range(3, 11):
        for inst in random_instances(OFFSET_SEED, m, count):
            g = Grasp(inst.grasp.positions, inst.grasp.normals, mu)
            o = exact.solve_optimal(g, inst.wrench)
            if o.status.value == "converged":
                out.append(("random", g, inst.wrench, o.force_norm))
    return out


def _measure(cases, options):
    """Per set: (instances, converged share, cost, median gap)."""
    res = {}
    for name in ("spheres", "random"):
        sub = [c for c in cases if c[0] == name]
        its, gaps = [], []
        for _, g, Q, no in sub:
            r = solve(g, Q, **options)
            if r.converged:
                its.append(r.iterations)
                gaps.append((r.force_norm - no) / max(no, 1e-12))
            else:
                its.append(CAP + 1)
        n = len(sub)
        res[name] = (
            n,
            len(gaps) / n if n else math.nan,
            float(np.mean(its)) if its else math.nan,
            float(np.median(gaps)) if gaps else math.nan,
        )
    return res


def fit_power_law(mu, dx):
    """Least-squares ``log dx = log a + b log mu``; returns (a, b)."""
    b, loga = np.polyfit(np.log(np.asarray(mu, float)), np.log(np.asarray(dx, float)), 1)
    return float(math.exp(loga)), float(b)


def _best_offsets(table, frictions, offsets):
    """dX*(mu) for the pooled cost under the gap bound (see the module docstring)."""
    best = []
    for mu in frictions:
        rows = [table[(mu, dx)] for dx in offsets]
        ref = {s: rows[0][s][3] for s in ("spheres", "random")}
        ok = []
        for dx, r in zip(offsets, rows):
            good = all(not (r[s][3] > ref[s] + GAP_BOUND) for s in ("spheres", "random") if r[s][0])
            cost = sum(r[s][2] * r[s][0] for s in ("spheres", "random") if r[s][0]) / max(
                1, sum(r[s][0] for s in ("spheres", "random"))
            )
            if good:
                ok.append((cost, dx))
        best.append(min(ok)[1] if ok else offsets[0])
    return best


def run_offset_friction(out, quick=False, count=None, rule_bases=None) -> Report:
    rep = Report("offset-friction")
    count = count or (4 if quick else 40)
    frictions = FRICTIONS[::5] if quick else FRICTIONS
    offsets = OFFSETS[::3] if quick else OFFSETS
    if rule_bases is None:
        from ..rule_bases import PRESETS

        rule_bases = PRESETS
    cases = {mu: _cases(mu, count, quick) for mu in frictions}
    rows, laws, data = [], {}, {}
    for rb in rule_bases:
        laws[rb] = {}
        for relative in (False, True):
            mode = "relative" if relative else "absolute"
            table = {}
            for mu in frictions:
                for dx in offsets:
                    r = _measure(
                        cases[mu],
                        {"rule_base": rb, "convergence_offset": dx, "relative_offset": relative},
                    )
                    table[(mu, dx)] = r
                    rows.append(
                        [rb, mode, mu, dx] + [x for s in ("spheres", "random") for x in r[s]]
                    )
            best = _best_offsets(table, frictions, offsets)
            a, b = fit_power_law(frictions, best)
            laws[rb][mode] = {
                "a": round(a, 6),
                "b": round(b, 6),
                "low": min(offsets),
                "high": max(offsets),
            }
            data[(rb, mode)] = (table, best)
            rep.say(
                f"{rb:5s} {mode:8s}: dX*(mu) = "
                + ", ".join(f"{mu:g}:{d:g}" for mu, d in zip(frictions, best))
                + f"; fit dX = {a:.4g} mu^{b:.3f}"
            )
    rep.add(
        write_csv(
            out / "offset_friction.csv",
            [
                "rule_base",
                "mode",
                "mu",
                "dX",
                "spheres_n",
                "spheres_share",
                "spheres_cost",
                "spheres_median_gap",
                "random_n",
                "random_share",
                "random_cost",
                "random_median_gap",
            ],
            rows,
        )
    )
    doc = {
        "what": (
            "convergence_offset='auto': dX(mu) = clip(a mu^b, low, high) "
            "at the grasp's mean friction"
        ),
        "source": "flrs-study offset-friction" + (" --quick" if quick else ""),
        "gap_bound": GAP_BOUND,
        "cost": f"mean updates, failures counted as {CAP + 1}",
        "frictions": list(frictions),
        "offsets": list(offsets),
        "random_seed": OFFSET_SEED,
        "random_count_per_m": count,
        "laws": laws,
    }
    (out / "offset_law.json").write_text(json.dumps(doc, indent=1) + "\n")
    rep.add(out / "offset_law.json")
    rep.data["laws"] = laws
    _plot(out, rep, data, frictions, offsets, laws)
    return rep


def _pooled_cost(r):
    n = r["spheres"][0] + r["random"][0]
    return (r["spheres"][2] * r["spheres"][0] + r["random"][2] * r["random"][0]) / max(1, n)


def _plot(out, rep, data, frictions, offsets, laws):
    """``offset_friction.png``: the cost against dX per mu (the data), one panel per rule
    base and mode; ``offset_friction_law.png``: dX*(mu) with the fitted laws."""
    plt = pyplot()
    keys = list(data)
    cols = max(1, len(keys) // 2)
    fig, axes = plt.subplots(2, cols, figsize=(5.5 * cols, 8.0), squeeze=False)
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(frictions)))
    for k, (rb, mode) in enumerate(keys):
        table, best = data[(rb, mode)]
        ax = axes[k % 2][k // 2]
        for c, mu, dstar in zip(colors, frictions, best):
            cost = [_pooled_cost(table[(mu, dx)]) for dx in offsets]
            ax.plot(offsets, cost, "-", color=c, lw=1, label=f"mu={mu:g}")
            ax.plot([dstar], [_pooled_cost(table[(mu, dstar)])], "o", color=c, ms=4)
        ax.set_xscale("log")
        ax.set_xlabel("dX [N]" if mode == "absolute" else "dX / ||Q|| [-]")
        ax.set_ylabel(f"mean updates (failure = {CAP + 1})")
        ax.set_title(f"rule base '{rb}', {mode} offset (dots: dX* under the gap bound)", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6, ncol=3)
    rep.add(save_figure(fig, out / "offset_friction.png"))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), squeeze=False)
    mus = np.linspace(min(frictions), max(frictions), 100)
    styles = {"seed": ("r", "o"), "tuned": ("b", "s")}
    for (rb, mode), (_table, best) in data.items():
        ax = axes[0][0 if mode == "absolute" else 1]
        col, mk = styles.get(rb, ("k", "^"))
        law = laws[rb][mode]
        ax.plot(frictions, best, mk, color=col, ms=5, label=f"dX* '{rb}'")
        ax.plot(
            mus,
            np.clip(law["a"] * mus ** law["b"], law["low"], law["high"]),
            "-",
            color=col,
            label=f"fit '{rb}': {law['a']:.3g} mu^{law['b']:.2f}",
        )
        ax.set_yscale("log")
        ax.set_xlabel("friction mu (every contact)")
        ax.set_ylabel("dX* [N]" if mode == "absolute" else "dX* / ||Q|| [-]")
        ax.set_title(
            f"{mode} offset: fewest updates with median gap <= gap(dX->0) + {GAP_BOUND:.0%}",
            fontsize=9,
        )
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    rep.add(save_figure(fig, out / "offset_friction_law.png"))

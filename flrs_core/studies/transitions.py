"""Seed appendix A.1.1: contact transitions (Figures A.1-A.6).

The 5-contact sphere of eq. (7.1) under the constant wrench
``Q = (-0.707, -0.707, 0, 0, 0, 0)``.  Contacts 1 and 3 start engaged (s = 1), the others
disengaged (s = 0); contacts 2, 4 and 5 (1-based) are then engaged in turn, ten steps
each (``s = 0.1, 0.2, ..., 1``), 31 states in all (step 0 = the two-contact grasp).

At every state FLRS solves the transitional grasp (``Grasp.with_engagement``; weighted
grasp matrix eq. A.3, offsets ``s_i dX``, internal-force use scaled by ``s_i``, eq. A.4)
in the project's consistent reading (flrs_core.flrs module docstring): the physical
forces satisfy ``W F = Q`` at every step, a contact with ``s_i = 0`` carries none, and
the forces vary continuously with ``s``.  For comparison the exact optimum with the same
engagement weights (``exact.solve_optimal``: norm weight ``1/s_i^2``, apex shift 0).

Files: ``transitions.csv``; ``transitions_forces.png`` (Figures A.1-A.5: the force
components of each contact vs step); ``transitions_norm.png`` (Figure A.6: norm(F)).
"""

from __future__ import annotations

import numpy as np

from .. import SEED_GRASPS, exact, solve
from .common import Report, pyplot, save_figure, seed_iterations, write_csv

__all__ = [
    "TRANSITION_WRENCH",
    "TRANSITION_ORDER",
    "STEPS_PER_CONTACT",
    "engagement_schedule",
    "run_transitions",
]

TRANSITION_WRENCH = np.array([-0.707, -0.707, 0.0, 0.0, 0.0, 0.0])
#: Contacts engaged in turn (0-based indices of contacts 2, 4, 5).
TRANSITION_ORDER = (1, 3, 4)
STEPS_PER_CONTACT = 10


def engagement_schedule(steps: int = STEPS_PER_CONTACT) -> np.ndarray:
    """Engagement vectors (1 + 3 steps, 5): contacts 1, 3 engaged, then 2, 4, 5 in turn."""
    s = np.array([1.0, 0.0, 1.0, 0.0, 0.0])
    out = [s.copy()]
    for c in TRANSITION_ORDER:
        for k in range(1, steps + 1):
            s[c] = k / steps
            out.append(s.copy())
    return np.array(out)


def run_transitions(out, quick=False) -> Report:
    rep = Report("transitions")
    g5 = SEED_GRASPS[5]
    S = engagement_schedule()
    k = S.shape[0]
    Ff = np.zeros((k, 5, 3))
    Fo = np.zeros((k, 5, 3))
    rows, status, its = [], [], []
    for t, s in enumerate(S):
        g = g5.with_engagement(s)
        r = solve(g, TRANSITION_WRENCH)
        o = exact.solve_optimal(g, TRANSITION_WRENCH)
        Ff[t], Fo[t] = r.forces, o.forces
        status.append(r.status.value)
        its.append(int(seed_iterations(r.iterations)))
        rows.append(
            [t]
            + [float(v) for v in s]
            + [
                r.status.value,
                its[-1],
                r.force_norm,
                o.force_norm,
                float(np.min(r.friction_margin)),
            ]
            + [float(v) for v in r.forces.ravel()]
            + [float(v) for v in o.forces.ravel()]
        )
    header = (
        ["step"]
        + [f"s{i + 1}" for i in range(5)]
        + ["flrs_status", "flrs_iterations_seed", "norm_flrs", "norm_optimal", "flrs_min_margin"]
        + [f"flrs_f{i + 1}{a}" for i in range(5) for a in "xyz"]
        + [f"opt_f{i + 1}{a}" for i in range(5) for a in "xyz"]
    )
    rep.add(write_csv(out / "transitions.csv", header, rows))
    plt = pyplot()
    steps = np.arange(k)
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    axes = axes.ravel()
    colors = {"x": "r", "y": "g", "z": "b"}
    for i in range(5):
        ax = axes[i]
        for a, comp in enumerate("xyz"):
            ax.plot(steps, Ff[:, i, a], ".-", color=colors[comp], label=f"FLRS f{i + 1}{comp}")
            ax.plot(
                steps, Fo[:, i, a], ":", color=colors[comp], lw=1.2, label=f"optimum f{i + 1}{comp}"
            )
        for b in (10, 20):
            ax.axvline(b + 0.5, color="gray", lw=0.6)
        ax.set_title(f"Figure A.{i + 1}: contact {i + 1}", fontsize=10)
        ax.set_ylabel("force, object frame [N]")
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=7, ncol=2)
    ax = axes[5]
    ax.plot(steps, S[:, 1], "-", label="s2")
    ax.plot(steps, S[:, 3], "-", label="s4")
    ax.plot(steps, S[:, 4], "-", label="s5")
    ax.set_title("engagement schedule", fontsize=10)
    ax.set_ylabel("engagement s [-]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    for ax in axes[3:]:
        ax.set_xlabel("transition step (10 per contact: 2, then 4, then 5) [-]")
    fig.suptitle(
        "Contact transitions, 5-contact sphere, Q = (-0.707, -0.707, 0, 0, 0, 0)", fontsize=11
    )
    rep.add(save_figure(fig, out / "transitions_forces.png"))
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ax.plot(steps, np.linalg.norm(Ff.reshape(k, -1), axis=1), "r.-", label="FLRS")
    ax.plot(
        steps,
        np.linalg.norm(Fo.reshape(k, -1), axis=1),
        "k--",
        label="exact optimum (same engagement)",
    )
    for b in (10, 20):
        ax.axvline(b + 0.5, color="gray", lw=0.6)
    ax.set_xlabel("transition step (10 per contact: 2, then 4, then 5) [-]")
    ax.set_ylabel("norm(F) [N]")
    ax.set_title("Figure A.6: norm(F) during the contact transitions")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    rep.add(save_figure(fig, out / "transitions_norm.png"))
    jumps = np.max(np.linalg.norm(np.diff(Ff, axis=0).reshape(k - 1, -1), axis=1))
    conv = sum(s == "converged" for s in status)
    rep.say(
        f"{k} states: FLRS converged {conv}/{k}, iterations (seed count) max {max(its)}; "
        f"norm(F) {np.linalg.norm(Ff[0]):.3f} N -> {np.linalg.norm(Ff[-1]):.3f} N "
        f"(optimum {np.linalg.norm(Fo[0]):.3f} -> {np.linalg.norm(Fo[-1]):.3f}); largest step "
        "change "
        f"||dF|| {jumps:.3f} N"
    )
    return rep

"""Seed chapter VI: how an FLRS solve converges (Figures 6.2-6.4, and ``a2_plot`` of
appendix B).

Two-contact example (sections 2.2.2, 6.1-6.2): contacts at (+-1, 0, 0) with inward
normals, mu = 0.4, ``Q = (1, 1, 0, 0, 0, 0)``; Nakamura's optimum is
``F = (-1.25, 0.5, 0, 2.25, 0.5, 0)`` (eq. 2.52).  Force components per iteration
(``history=True``), iterations counted as the seed does (its pseudoinverse start is 1):

* ``two_contact_fig6_2.png`` -- Figure 6.2: no convergence cone (dX = 0), no extrapolated
  step; the seed: still outside the cones after 30 iterations.
* ``two_contact_fig6_3.png`` -- Figure 6.3: convergence cone dX = 0.05 (eqs. 6.1-6.5);
  the seed: 24 iterations.
* ``two_contact_fig6_4.png`` -- Figure 6.4: dX = 0.05 and the extrapolated step
  ``k_bar`` (eq. 6.7); the seed: five iterations.
* ``two_contact.csv`` -- the iterates of the three runs.

Convergence pictures per contact, like the seed's ``a2_plot``:
``convergence_cones_two_contact.png`` (the Figure 6.4 run) and ``convergence_cones_m3.png``
(the planar wrench of eq. 7.2 on which FLRS needs the most iterations on the 3-contact
sphere).  One panel per contact in its local frame: normal component up, tangential
component (along the main direction of that contact's tangential path) across; the
friction cone, the convergence cone, the force path per iteration with the error
vectors (eq. 4.3 / 6.5) and the exact optimum; plus an overview panel in the object x-y
plane (object outline, contact forces, the commanded force).  Data:
``convergence_paths_two_contact.csv``, ``convergence_paths_m3.csv``.
"""

from __future__ import annotations

import numpy as np

from .. import SEED_GRASPS, Grasp, exact, solve
from .common import Report, planar_wrenches, pyplot, save_figure, write_csv

__all__ = ["TWO_CONTACT_RUNS", "two_contact_grasp", "run_two_contact", "cone_picture"]

#: (figure, title, FLRS options) of the three two-contact runs.
TWO_CONTACT_RUNS = (
    (
        "6.2",
        "no convergence cone, no extrapolated step",
        {"convergence_offset": 0.0, "extrapolate": False, "max_iterations": 29},
    ),
    ("6.3", "convergence cone dX = 0.05", {"convergence_offset": 0.05, "extrapolate": False}),
    (
        "6.4",
        "convergence cone dX = 0.05 and extrapolated step (6.7)",
        {"convergence_offset": 0.05, "extrapolate": True},
    ),
)
TWO_CONTACT_WRENCH = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
NAKAMURA_TWO_CONTACT = np.array([[-1.25, 0.5, 0.0], [2.25, 0.5, 0.0]])


def two_contact_grasp(mu: float = 0.4) -> Grasp:
    """The seed's two-contact example (eq. 2.40): p = (+-1, 0, 0), inward normals."""
    return Grasp([[1.0, 0, 0], [-1.0, 0, 0]], [[-1.0, 0, 0], [1.0, 0, 0]], mu)


def run_two_contact(out, quick=False) -> Report:
    """Figures 6.2-6.4 and the per-contact convergence pictures."""
    rep = Report("two-contact")
    g = two_contact_grasp()
    plt = pyplot()
    rows = []
    last = None
    for fig_id, title, opts in TWO_CONTACT_RUNS:
        r = solve(g, TWO_CONTACT_WRENCH, history=True, **opts)
        H = r.history["forces"]
        its = np.arange(1, H.shape[0] + 1)
        ctrl = np.concatenate((r.history["controlling"], [-1]))
        ext = np.concatenate((r.history["extrapolated"], [False]))
        for t in range(H.shape[0]):
            rows.append(
                [fig_id, int(its[t])]
                + [float(v) for v in H[t].ravel()]
                + [int(ctrl[t]) + 1 if ctrl[t] >= 0 else 0, int(ext[t])]
            )
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for i, ax in enumerate(axes):
            for k, (axis, colour, style, size) in enumerate(
                (("x", "r", "o-", 4), ("y", "g", "*-", 6))
            ):
                ax.plot(its, H[:, i, k], colour + style, ms=size, label=f"F{i + 1}{axis}")
                value = NAKAMURA_TWO_CONTACT[i, k]
                label = f"Nakamura F{i + 1}{axis} = {value}"
                ax.axhline(value, color=colour, ls=":", lw=1, label=label)
            ax.set_xlabel("iteration (seed count: the pseudoinverse start is 1) [-]")
            ax.set_ylabel(f"contact {i + 1} force [N]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle(
            f"Figure {fig_id}: FLRS two-contact solution, {title}: "
            f"{r.status.value} after {H.shape[0]} iterations",
            fontsize=10,
        )
        rep.add(save_figure(fig, out / f"two_contact_fig{fig_id.replace('.', '_')}.png"))
        rep.say(
            f"Figure {fig_id} ({title}): {r.status.value}, {H.shape[0]} iterations (seed count), "
            f"F = {np.round(r.forces[:, :2].ravel(), 3).tolist()}"
        )
        last = r
    header = [
        "figure",
        "iteration_seed",
        "f1x",
        "f1y",
        "f1z",
        "f2x",
        "f2y",
        "f2z",
        "controlling_contact",
        "extrapolated_step",
    ]
    rep.add(write_csv(out / "two_contact.csv", header, rows))
    rep.files += cone_picture(
        g,
        TWO_CONTACT_WRENCH,
        last,
        out,
        "two_contact",
        "two-contact example, dX = 0.05, extrapolated step",
        0.05,
    )
    g3 = SEED_GRASPS[3]
    Q = planar_wrenches()
    its = [solve(g3, q).iterations for q in Q]
    b = int(np.argmax(its))
    r3 = solve(g3, Q[b], history=True)
    rep.files += cone_picture(
        g3,
        Q[b],
        r3,
        out,
        "m3",
        f"3 contacts, planar wrench i = {b + 1} (theta = {5 * (b + 1)} deg)",
        0.05,
    )
    rep.say(
        f"3 contacts: slowest planar wrench i={b + 1}: {r3.iterations + 1} iterations (seed count)"
    )
    return rep


def _local(grasp, F):
    """Local components (k, m, 3) = (normal, t1, t2) of forces (k, m, 3)."""
    return np.einsum("mab,kma->kmb", grasp.frames, F)


def cone_picture(grasp, wrench, result, out, tag, title, offset):
    """The ``a2_plot``-style picture of one FLRS solve; returns [png, csv] paths."""
    plt = pyplot()
    H = result.history["forces"]
    E = result.history["errors"]
    ctrl = np.concatenate((result.history["controlling"], [-1]))
    m = grasp.m
    L = _local(grasp, H)
    LE = _local(grasp, E)
    opt = exact.solve_optimal(grasp, np.asarray(wrench, dtype=float))
    Lo = _local(grasp, opt.forces[None])[0]
    rows = []
    for t in range(H.shape[0]):
        for i in range(m):
            rows.append(
                [t + 1, i + 1]
                + [float(v) for v in H[t, i]]
                + [float(v) for v in L[t, i]]
                + [float(v) for v in E[t, i]]
                + [int(ctrl[t] == i)]
            )
    csv = write_csv(
        out / f"convergence_paths_{tag}.csv",
        [
            "iteration_seed",
            "contact",
            "fx",
            "fy",
            "fz",
            "f_normal",
            "f_t1",
            "f_t2",
            "err_x",
            "err_y",
            "err_z",
            "controlling",
        ],
        rows,
    )
    ncol = min(m + 1, 3)
    nrow = int(np.ceil((m + 1) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 4.0 * nrow), squeeze=False)
    axes = axes.ravel()
    ax = axes[0]
    th = np.linspace(0, 2 * np.pi, 200)
    ax.plot(
        np.cos(th) * grasp.scale, np.sin(th) * grasp.scale, "c-", lw=1, label="object (x-y section)"
    )
    Ff = H[-1]
    sc = 0.5 / max(np.max(np.linalg.norm(Ff, axis=1)), 1e-9)
    for i in range(m):
        p = grasp.positions[i]
        ax.annotate(
            "",
            xy=(p[0] + sc * Ff[i, 0], p[1] + sc * Ff[i, 1]),
            xytext=(p[0], p[1]),
            arrowprops=dict(arrowstyle="->", color="r", lw=2),
        )
        ax.plot(p[0], p[1], "ko", ms=4)
        ax.text(p[0] * 1.12, p[1] * 1.12 + 0.05, f"{i + 1}", fontsize=9)
    q = np.asarray(wrench)[:3]
    ax.annotate(
        "",
        xy=(0.5 * q[0] / max(np.linalg.norm(q), 1e-9), 0.5 * q[1] / max(np.linalg.norm(q), 1e-9)),
        xytext=(0, 0),
        arrowprops=dict(arrowstyle="->", color="y", lw=2.5),
    )
    ax.plot([], [], "r-", lw=2, label="final contact forces (scaled)")
    ax.plot([], [], "y-", lw=2.5, label="commanded force Q (direction)")
    ax.set_aspect("equal")
    ax.set_xlabel("object x [m]")
    ax.set_ylabel("object y [m]")
    ax.set_title("object frame, x-y plane", fontsize=9)
    ax.legend(fontsize=6, loc="lower left")
    ax.grid(alpha=0.3)
    cmap = plt.get_cmap("viridis")
    for i in range(m):
        ax = axes[i + 1]
        mu = grasp.friction[i]
        tang = L[:, i, 1:]
        span = tang - tang[0]
        if np.max(np.abs(span)) > 1e-12:
            _, _, vt = np.linalg.svd(span)
            u = vt[0]
        elif np.linalg.norm(tang[0]) > 1e-12:
            u = tang[0] / np.linalg.norm(tang[0])
        else:
            u = np.array([1.0, 0.0])
        if (tang[-1] @ u) < 0:
            u = -u
        x = tang @ u
        y = L[:, i, 0]
        top = max(1.2 * np.max(np.abs(y)), 1.2 * np.max(np.abs(x)) / mu, 0.3)
        ax.fill_between([-mu * top, 0, mu * top], [top, 0, top], top, color="g", alpha=0.08)
        ax.plot(
            [-mu * top, 0, mu * top],
            [top, 0, top],
            "g-",
            lw=1.5,
            label=f"friction cone, mu = {mu:g}",
        )
        ax.plot(
            [-mu * (top - offset), 0, mu * (top - offset)],
            [top, offset, top],
            "b--",
            lw=1,
            label=f"convergence cone, dX = {offset:g}",
        )
        for t in range(len(x)):
            e = LE[t, i]
            if np.linalg.norm(e) > 1e-12:
                ax.annotate(
                    "",
                    xy=(x[t] + e[1:] @ u, y[t] + e[0]),
                    xytext=(x[t], y[t]),
                    arrowprops=dict(arrowstyle="->", color="orange", lw=0.8),
                )
        ax.plot(x, y, "-", color="gray", lw=0.8)
        sca = ax.scatter(x, y, c=np.arange(1, len(x) + 1), cmap=cmap, s=22, zorder=3)
        ax.plot(x[0], y[0], "ks", mfc="none", ms=8, label="pseudoinverse start")
        ax.plot(Lo[i, 1:] @ u, Lo[i, 0], "r*", ms=11, label="exact optimum")
        ax.plot([], [], color="orange", label="error to the convergence cone")
        ax.set_xlabel("tangential force along the path direction [N]")
        ax.set_ylabel("normal force [N]")
        ax.set_title(f"contact {i + 1} (local frame)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.set_ylim(min(-0.1, np.min(y) - 0.1), top)
        ax.set_xlim(
            -mu * top * 1.3 - 0.1 + min(0, np.min(x)), mu * top * 1.3 + 0.1 + max(0, np.max(x))
        )
        if i == 0:
            ax.legend(fontsize=6, loc="lower right")
        fig.colorbar(sca, ax=ax, label="iteration (seed count)", fraction=0.046)
    for ax in axes[m + 1 :]:
        ax.axis("off")
    fig.suptitle(
        f"FLRS convergence per contact (seed a2_plot): {title}; "
        f"{result.status.value}, {H.shape[0]} iterations",
        fontsize=10,
    )
    png = save_figure(fig, out / f"convergence_cones_{tag}.png")
    return [png, csv]

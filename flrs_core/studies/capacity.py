"""Wrench capacity over the wrench direction (issue #14), the seed's spheres.

For the seed's 3/4/5-contact spheres (eq. 7.1, mu = 0.4) and the 72 planar unit
wrenches of eq. (7.2), :func:`flrs_core.wrench_capacity` of each direction under four
contact models:

* ``cones``: friction cones only (today's model): the capacity is ``inf`` for every
  direction that can be held at all (nothing bounds a cone);
* ``ceiling 2 N`` and ``ceiling 1 N``: a ceiling on every contact's normal force;
* ``grip 0.5 N, ceiling 2 N``: the same ceiling with a minimum grip.

Each finite capacity ``t`` is checked here with the exact solver: ``t`` times the
wrench (shrunk by :data:`CHECK_RTOL`) is held, ``t`` (grown by it) is not (its status,
``infeasible`` with a certificate or, this close to the boundary, ``failed``, is kept).

Files: ``capacity.csv`` (sphere, model, direction, capacity, both checks) and
``capacity_planar.png`` (capacity [N] over the direction, one panel per sphere).
"""

from __future__ import annotations

import math

import numpy as np

from .. import SEED_GRASPS, Grasp, solve, wrench_capacity
from .common import Report, planar_angles, planar_wrenches, pyplot, save_figure, write_csv

__all__ = ["MODELS", "CHECK_RTOL", "model_grasp", "run_capacity"]

#: Contact models: name -> (minimum grip [N], ceiling [N]) on every contact.
MODELS = {
    "cones": (None, None),
    "ceiling 2 N": (None, 2.0),
    "ceiling 1 N": (None, 1.0),
    "grip 0.5 N, ceiling 2 N": (0.5, 2.0),
}
#: Relative step either side of a capacity at which it is checked by a solve.
CHECK_RTOL = 1e-6


def model_grasp(grasp: Grasp, lo, hi) -> Grasp:
    """The same contacts with normal force bounds ``lo``, ``hi`` [N] (None: none)."""
    return Grasp(
        grasp.positions,
        grasp.normals,
        grasp.friction,
        min_normal_force=lo,
        max_normal_force=hi,
    )


def _checks(grasp: Grasp, Q: np.ndarray, t: float):
    """``(held below, not held above, status above)`` for a finite capacity t > 0."""
    below = solve(grasp, (1.0 - CHECK_RTOL) * t * Q, method="optimal")
    above = solve(grasp, (1.0 + CHECK_RTOL) * t * Q, method="optimal")
    return bool(below.converged), not above.converged, above.status.value


def run_capacity(out, quick=False) -> Report:
    rep = Report("capacity")
    Qs = planar_wrenches()
    step = 6 if quick else 1  # quick: every sixth direction
    idx = range(0, len(Qs), step)
    rows = []
    curves: dict = {}
    bad = uncertified = 0
    for m in (3, 4, 5):
        for name, (lo, hi) in MODELS.items():
            g = model_grasp(SEED_GRASPS[m], lo, hi)
            caps = []
            for i in idx:
                t = wrench_capacity(g, Qs[i])
                held = refused = status = ""
                if math.isfinite(t) and t > 0.0:
                    ok_below, ok_above, status = _checks(g, Qs[i], t)
                    held, refused = int(ok_below), int(ok_above)
                    bad += (not ok_below) + (not ok_above)
                    uncertified += status != "infeasible"
                rows.append((m, name, i + 1, t, held, refused, status))
                caps.append(t)
            curves[(m, name)] = np.array(caps)
    rep.add(
        write_csv(
            out / "capacity.csv",
            ("m", "model", "direction", "capacity", "held_below", "refused_above", "above"),
            rows,
        )
    )
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    deg = np.degrees(planar_angles())[list(idx)]
    finite_caps = [c[np.isfinite(c)] for c in curves.values()]
    top = 1.15 * max([float(c.max()) for c in finite_caps if c.size] + [1.0])
    for ax, m in zip(axes, (3, 4, 5)):
        for name in MODELS:
            c = curves[(m, name)]
            if name == "cones":  # inf where holdable: marked at the top of the panel
                held = np.isinf(c) & (c > 0)
                ax.plot(deg[held], np.full(held.sum(), 0.95 * top), "k|", label="cones: unbounded")
                continue
            ax.plot(deg, np.where(np.isfinite(c), np.maximum(c, 0.0), np.nan), label=name)
        ax.set_title(f"{m}-contact sphere")
        ax.set_xlabel("wrench direction t [deg] (eq. 7.2)")
        ax.set_ylim(0.0, top)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("capacity [N] (largest holdable multiple)")
    axes[0].legend(fontsize=8, loc="upper left")
    rep.add(save_figure(fig, out / "capacity_planar.png"))
    finite = [r for r in rows if math.isfinite(r[3]) and r[3] > 0.0]
    rep.say(
        f"{len(rows)} capacities, {len(finite)} finite and positive; "
        f"{bad} solver checks disagreed; {uncertified} just above without a certificate"
    )
    rep.data["disagreements"] = bad
    rep.data["uncertified_above"] = uncertified
    return rep

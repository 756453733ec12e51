"""Seeded random grasp instances for tests, benchmarks and studies.

Contacts lie on the surface of a sphere, an ellipsoid or a box centred at the object
origin, with inward unit normals (object frame, positions in m), friction uniform in
[0.2, 1.0] and wrenches with every component uniform in [-1, 1] (force N, moment N m;
the seed's random study).  Two families:

* ``"spread"``: contacts anywhere on the surface.  For m >= 3 most wrenches are
  feasible (force closure is likely); m = 2 grasps have rank-5 grasp matrices, so most
  random wrenches are infeasible (the moment about the contact axis is unreachable).
* ``"one-sided"``: contacts on one side of the object (a cap of a sphere/ellipsoid or
  one to three box faces sharing a corner).  Such grasps cannot resist many wrench
  directions: a good share of random wrenches is infeasible.

Feasibility is *not* labelled here (that would need a solver); a study decides with a
solver and, for infeasible instances, checks the solver's certificate.

>>> inst = random_instances(seed=1, m=4, count=3)
>>> len(inst), inst[0].grasp.m
(3, 4)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import _validation as v
from .errors import FLRSInputError
from .grasp import Grasp

__all__ = [
    "SHAPES",
    "FAMILIES",
    "Instance",
    "surface_points",
    "random_grasp",
    "random_wrench",
    "random_instances",
]

#: Object shapes the generator places contacts on.
SHAPES = ("sphere", "ellipsoid", "box")
#: Contact placement families.
FAMILIES = ("spread", "one-sided")


class Instance(NamedTuple):
    """One random test case: a grasp, a wrench (6,) [N, N m], and how it was made."""

    grasp: Grasp
    wrench: np.ndarray
    shape: str
    family: str


def _unit_vectors(rng: np.random.Generator, k: int) -> np.ndarray:
    u = rng.normal(size=(k, 3))
    return u / np.linalg.norm(u, axis=1)[:, None]


def surface_points(
    rng: np.random.Generator, shape: str, size: np.ndarray, k: int, one_sided: bool = False
):
    """``k`` points on the surface of ``shape`` with inward unit normals.

    Parameters
    ----------
    rng : numpy Generator
    shape : "sphere" (``size[0]`` = radius), "ellipsoid" (semi-axes ``size``) or "box"
        (half-extents ``size``), centred at the origin [m].
    size : (3,) array [m]
    k : number of points
    one_sided : restrict the points to one side (the cap ``u . a >= 0.3`` around a
        random axis ``a`` for the round shapes; the faces of one box corner).

    Returns
    -------
    positions (k, 3) [m], normals (k, 3) inward unit vectors, object frame.
    """
    if shape in ("sphere", "ellipsoid"):
        axes = np.full(3, size[0]) if shape == "sphere" else np.asarray(size, float)
        u = _unit_vectors(rng, k)
        if one_sided:
            a = _unit_vectors(rng, 1)[0]
            for j in range(k):
                while u[j] @ a < 0.3:
                    u[j] = _unit_vectors(rng, 1)[0]
        p = u * axes
        n = -p / axes**2
        return p, n / np.linalg.norm(n, axis=1)[:, None]
    if shape == "box":
        h = np.asarray(size, float)
        faces = np.array([(ax, sg) for ax in range(3) for sg in (-1.0, 1.0)])
        area = np.array([np.prod(np.delete(h, int(ax))) for ax, _ in faces])
        allowed = np.arange(6)
        if one_sided:
            signs = rng.choice((-1.0, 1.0), size=3)
            n_faces = int(rng.integers(1, 4))
            axes_used = rng.choice(3, size=n_faces, replace=False)
            allowed = np.array([2 * ax + (0 if signs[ax] < 0 else 1) for ax in axes_used])
        prob = area[allowed] / area[allowed].sum()
        pick = allowed[rng.choice(len(allowed), size=k, p=prob)]
        p = rng.uniform(-1.0, 1.0, size=(k, 3)) * h
        n = np.zeros((k, 3))
        for j, f in enumerate(pick):
            ax, sg = int(faces[f, 0]), faces[f, 1]
            p[j, ax] = sg * h[ax]
            n[j, ax] = -sg
        return p, n
    raise FLRSInputError("shape", f"expected one of {SHAPES}, got {shape!r}")


def random_grasp(
    rng: np.random.Generator,
    m: int,
    shape: str = "sphere",
    family: str = "spread",
    *,
    min_separation: float = 0.05,
) -> Grasp:
    """A random ``m``-contact grasp on ``shape`` (size 0.5-1.5 m per axis), friction U(0.2, 1).

    Contacts closer than ``min_separation`` times the object size are redrawn.
    """
    if family not in FAMILIES:
        raise FLRSInputError("family", f"expected one of {FAMILIES}, got {family!r}")
    size = rng.uniform(0.5, 1.5, size=3)
    for _ in range(1000):
        p, n = surface_points(rng, shape, size, m, one_sided=(family == "one-sided"))
        d = np.linalg.norm(p[:, None] - p[None], axis=2)
        np.fill_diagonal(d, np.inf)
        if d.min() >= min_separation * size.max():
            break
    mu = rng.uniform(0.2, 1.0, size=m)
    return Grasp(p, n, mu)


def random_wrench(rng: np.random.Generator) -> np.ndarray:
    """A wrench with every component uniform in [-1, 1] (N, N m), the seed's random study."""
    return rng.uniform(-1.0, 1.0, size=6)


def random_instances(
    seed: int, m: int, count: int = 100, *, shapes=SHAPES, one_sided_fraction: float = 0.3
) -> list:
    """``count`` random (grasp, wrench) instances with ``m`` contacts, reproducible by ``seed``.

    Shapes cycle through ``shapes``; a fraction ``one_sided_fraction`` of the grasps is
    one-sided (many infeasible wrenches), the rest spread.

    Returns
    -------
    list of :class:`Instance` ``(grasp, wrench, shape, family)``.
    """
    seed = v.integer(seed, "seed", low=0)
    m = v.integer(m, "m", low=2)
    count = v.integer(count, "count", low=0)
    frac = v.real_scalar(one_sided_fraction, "one_sided_fraction", low=0.0, high=1.0)
    shapes = tuple(shapes)
    if not shapes or any(s not in SHAPES for s in shapes):
        raise FLRSInputError(
            "shapes", f"expected a non-empty selection of {SHAPES}, got {shapes!r}"
        )
    rng = np.random.default_rng([seed, m])
    out = []
    for j in range(count):
        shape = shapes[j % len(shapes)]
        family = "one-sided" if rng.uniform() < frac else "spread"
        g = random_grasp(rng, m, shape, family)
        out.append(Instance(g, random_wrench(rng), shape, family))
    return out

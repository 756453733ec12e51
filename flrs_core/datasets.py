"""Synthetic grasp datasets for :func:`flrs_core.solve_many` and ``flrs-batch``.

:func:`synthetic_grasps` draws k grasps of m contacts on spheres, as arrays;
:func:`write_synthetic_parquet` writes them in the ``flrs-batch`` schema (see
:mod:`flrs_core.batch_cli`).  numpy only; Parquet needs pyarrow (the ``dataset`` extra).

>>> d = synthetic_grasps(5, 4, seed=1)
>>> d.positions.shape, d.wrenches.shape
((5, 4, 3), (5, 6))
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import _validation as v

__all__ = ["SyntheticGrasps", "synthetic_grasps", "write_synthetic_parquet"]


class SyntheticGrasps(NamedTuple):
    """k grasps of m contacts: ``positions`` (k, m, 3) [m], ``normals`` (k, m, 3) inward
    unit, ``friction`` (k, m), ``wrenches`` (k, 6) [N, N m], object frame."""

    positions: np.ndarray
    normals: np.ndarray
    friction: np.ndarray
    wrenches: np.ndarray
    #: (k, m) contact-model arrays when drawn with ``model=True``, else None.
    min_normal_force: np.ndarray | None = None
    max_normal_force: np.ndarray | None = None
    torsional_friction: np.ndarray | None = None


def synthetic_grasps(
    k: int, m: int, seed: int = 0, *, one_sided_fraction: float = 0.2, model: bool = False
):
    """k random grasps: m contacts on a sphere of radius 0.03-0.15 m centred near the
    origin (within 2 cm), friction U(0.3, 1.0), and a wrench of gravity on 0.1-2 kg plus
    a disturbance (force U(-2, 2) N per axis, moment U(-0.1, 0.1) N m).

    A fraction ``one_sided_fraction`` of the grasps has every contact on one hemisphere
    (many of those cannot hold their wrench: infeasible rows).  Reproducible by ``seed``.

    ``model=True`` also draws a contact model per contact (after the rest, so the other
    arrays do not change): ``min_normal_force`` U(0, 0.5) N, ``max_normal_force``
    U(5, 40) N (inf, no ceiling, for a tenth of the contacts), ``torsional_friction``
    U(0, 0.01) m (0, a point contact, for a third).
    """
    k = v.integer(k, "k", low=0)
    m = v.integer(m, "m", low=2)
    frac = v.real_scalar(one_sided_fraction, "one_sided_fraction", low=0.0, high=1.0)
    rng = np.random.default_rng([seed, m, k])
    u = rng.normal(size=(k, m, 3))
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    one_sided = rng.uniform(size=k) < frac
    axis = rng.normal(size=(k, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    side = np.einsum("kmi,ki->km", u, axis)
    flip = one_sided[:, None] & (side < 0.0)
    u = np.where(flip[..., None], u - 2.0 * side[..., None] * axis[:, None, :], u)
    radius = rng.uniform(0.03, 0.15, size=(k, 1, 1))
    center = rng.uniform(-0.02, 0.02, size=(k, 1, 3))
    positions = center + radius * u
    normals = -u
    friction = rng.uniform(0.3, 1.0, size=(k, m))
    wrenches = np.empty((k, 6))
    wrenches[:, :3] = rng.uniform(-2.0, 2.0, size=(k, 3))
    wrenches[:, 2] -= 9.81 * rng.uniform(0.1, 2.0, size=k)
    wrenches[:, 3:] = rng.uniform(-0.1, 0.1, size=(k, 3))
    if not model:
        return SyntheticGrasps(positions, normals, friction, wrenches)
    lo = rng.uniform(0.0, 0.5, size=(k, m))
    hi = np.where(rng.uniform(size=(k, m)) < 0.1, np.inf, rng.uniform(5.0, 40.0, size=(k, m)))
    gamma = np.where(rng.uniform(size=(k, m)) < 1 / 3, 0.0, rng.uniform(0.0, 0.01, size=(k, m)))
    return SyntheticGrasps(positions, normals, friction, wrenches, lo, hi, gamma)


def write_synthetic_parquet(
    path,
    k: int,
    m: int,
    seed: int = 0,
    *,
    chunk: int = 200_000,
    one_sided_fraction: float = 0.2,
    model: bool = False,
) -> int:
    """Write :func:`synthetic_grasps` (k grasps of m contacts) to the Parquet file ``path``
    in the ``flrs-batch`` schema, ``chunk`` grasps per row group (memory bounded by
    the chunk); grasp ``grasp_id`` i of chunk c is drawn with seed ``(seed, c)``.
    ``model=True``: with the contact-model columns (see :func:`synthetic_grasps`).
    Returns the number of rows written."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from .batch_cli import MODEL_COLUMNS, table_from_arrays

    k = v.integer(k, "k", low=0)
    chunk = v.integer(chunk, "chunk", low=1)

    def table(n, c, first):
        d = synthetic_grasps(
            n, m, seed * 1_000_003 + c, one_sided_fraction=one_sided_fraction, model=model
        )
        ids = np.arange(first, first + n, dtype=np.int64)
        extra = {name: getattr(d, name) for name in MODEL_COLUMNS} if model else {}
        return table_from_arrays(ids, d.positions, d.normals, d.friction, d.wrenches, **extra)

    schema = table(0, 0, 0).schema
    with pq.ParquetWriter(str(path), schema) as writer:
        for c, first in enumerate(range(0, k, chunk)):
            writer.write_table(table(min(chunk, k - first), c, first))
        if k == 0:
            writer.write_table(pa.Table.from_pylist([], schema=schema))
    return k

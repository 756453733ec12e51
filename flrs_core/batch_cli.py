"""``flrs-batch``: solve a grasp dataset (Parquet) chunk by chunk with :func:`solve_many`.

Input schema (one row per grasp; list columns for the contacts, m may differ by row)::

    grasp_id          int64
    positions         list<fixed_size_list<double, 3>> or list<list<double>>  m x 3 [m]
    normals           the same                                    m x 3, inward
    friction          list<double>                                m, Coulomb mu > 0
    wrench            list<double> or fixed_size_list<double, 6>  6 [N, N m]
    engagement        list<double>, optional                      m, in [0, 1]
    min_normal_force  list<double>, optional                      m [N], >= 0 (default 0)
    max_normal_force  list<double>, optional                      m [N], >= min, inf: none
    torsional_friction list<double>, optional                     m [m], >= 0 (default 0)

all in the object frame; the last three are :class:`flrs_core.Grasp`'s contact model
(keywords of the same names; an absent column means the defaults for every row).
Output (Parquet, the same row order)::

    grasp_id, status (str), converged (bool), iterations (int64), residual (double),
    force_norm (double, ||F|| [N]), min_margin (double [N]), method (str),
    forces list<fixed_size_list<double, 3>>  (m x 3 [N])
    torques list<double>  (m [N m], moments about the normals; only when the input
                          has a torsional_friction column)
    capacity (double, only with --capacity: flrs_core.wrench_capacity of the grasp and
              its wrench, the largest multiple of the wrench it holds; inf: any)

Usage::

    flrs-batch solve IN.parquet OUT.parquet [--chunk N] [--method optimal|flrs] [--workers N]
                     [--capacity] [--scheduler local|ADDRESS [--dask-workers N]]
    flrs-batch generate OUT.parquet --grasps K [--contacts M] [--seed S] [--model]

Memory is bounded by the chunk (``--chunk`` rows are read, solved and written at a
time) and the input's row groups.  A bad input (a missing column, a ragged row, a NaN, a
contact-model value out of range, a grasp that :class:`flrs_core.Grasp` refuses) stops
the run with a one-line error naming the row (and the contact) and exit code 2; the
output is written to a temporary file that is renamed only when every chunk is done, so
nothing is ever written half.  A progress line goes to stderr, a summary (counts by
status, force-norm and capacity quantiles, where the time went) to stdout; the
quantiles are kept in memory bounded by the spread of the values, not their count
(:class:`QuantileSketch`).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .constants import MAGNITUDE_LIMIT
from .errors import FLRSInputError

# SCHEMA comes from the module __getattr__ below (pyarrow imported on first use).
__all__ = [
    "main",
    "SCHEMA",  # noqa: F822
    "REQUIRED",
    "OPTIONAL",
    "MODEL_COLUMNS",
    "Chunk",
    "read_chunk",
    "run_solve",
    "table_from_arrays",
    "BatchInputError",
    "QuantileSketch",
]

#: Columns every input must have.
REQUIRED = ("grasp_id", "positions", "normals", "friction", "wrench")
#: The contact-model columns (one number per contact; absent: the defaults 0, inf, 0).
MODEL_COLUMNS = ("min_normal_force", "max_normal_force", "torsional_friction")
#: Optional columns.
OPTIONAL = ("engagement",) + MODEL_COLUMNS


def _pa():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ModuleNotFoundError:  # pragma: no cover - depends on the install
        raise SystemExit("flrs-batch: needs pyarrow; pip install 'flrs[dataset]'") from None
    return pa, pq


def _schema():
    pa, _ = _pa()
    vec3 = pa.list_(pa.list_(pa.float64(), 3))
    return pa.schema(
        [
            ("grasp_id", pa.int64()),
            ("positions", vec3),
            ("normals", vec3),
            ("friction", pa.list_(pa.float64())),
            ("wrench", pa.list_(pa.float64(), 6)),
        ]
    )


class BatchInputError(ValueError):
    """A dataset that flrs-batch cannot solve; the message names the row."""


def __getattr__(name):  # SCHEMA without importing pyarrow at import time
    if name == "SCHEMA":
        return _schema()
    raise AttributeError(name)


def table_from_arrays(ids, positions, normals, friction, wrenches, **optional):
    """A pyarrow Table in the input schema from arrays: ``ids`` (k,), ``positions`` and
    ``normals`` (k, m, 3), ``friction`` (k, m), ``wrenches`` (k, 6), and any of the
    optional columns (``engagement``, ``min_normal_force``, ``max_normal_force``,
    ``torsional_friction``) as (k, m) arrays, in that order after the required ones."""
    pa, _ = _pa()
    k, m = positions.shape[:2]
    offsets = pa.array(np.arange(0, k * m + 1, m, dtype=np.int32))

    def contacts(a):
        inner = pa.FixedSizeListArray.from_arrays(pa.array(a.reshape(-1)), 3)
        return pa.ListArray.from_arrays(offsets, inner)

    def per_contact(a):
        return pa.ListArray.from_arrays(offsets, pa.array(np.asarray(a, np.float64).reshape(-1)))

    unknown = sorted(set(optional) - set(OPTIONAL))
    if unknown:
        raise TypeError(f"table_from_arrays: unknown column {unknown[0]!r}")
    schema = _schema()
    arrays = [
        pa.array(ids, pa.int64()),
        contacts(positions),
        contacts(normals),
        per_contact(friction),
        pa.FixedSizeListArray.from_arrays(pa.array(wrenches.reshape(-1)), 6),
    ]
    for name in OPTIONAL:
        if optional.get(name) is not None:
            arrays.append(per_contact(np.broadcast_to(optional[name], (k, m))))
            schema = schema.append(pa.field(name, pa.list_(pa.float64())))
    return pa.Table.from_arrays(arrays, schema=schema)


# ----------------------------------------------------------------------------------
# reading a chunk
# ----------------------------------------------------------------------------------
class Chunk(NamedTuple):
    """One record batch as numpy arrays, c the batch's contacts (sum of ``m``):
    ``ids`` (n,), ``m`` (n,) contacts per row, ``positions`` and ``normals`` (c, 3),
    ``friction`` (c,), ``engagement`` (c,) or None, ``wrenches`` (n, 6), ``model`` the
    contact-model columns present (name -> (c,) array; absent: the defaults)."""

    ids: np.ndarray
    m: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    friction: np.ndarray
    engagement: np.ndarray | None
    wrenches: np.ndarray
    model: dict


class _Where:
    """Names the row (and contact) of a flat value index, for error messages only: the
    index arithmetic runs when a value is bad, never on the hot path."""

    def __init__(self, first_row, ids, m):
        self.first_row, self.ids, self.m = first_row, ids, m

    def row(self, r):
        return _row_name(self.first_row, int(r), self.ids)

    def value(self, i, width, per_contact=True):
        """The row (and contact, when ``per_contact``) of value ``i`` of a column with
        ``width`` values per contact (per row when not ``per_contact``)."""
        if not per_contact:
            return self.row(i // width)
        ends = np.cumsum(self.m)
        c = int(i) // width
        r = int(np.searchsorted(ends, c, side="right"))
        return f"{self.row(r)}, contact {c - (int(ends[r]) - int(self.m[r]))}"


def _row_name(first_row, r, ids):
    return f"row {first_row + r} (grasp_id {ids[r]})"


def _lengths(col):
    """Per-row list lengths of a list or fixed-size-list column (numpy int64)."""
    pa, _ = _pa()
    if pa.types.is_fixed_size_list(col.type):
        return np.full(len(col), col.type.list_size, dtype=np.int64)
    import pyarrow.compute as pc

    return pc.list_value_length(col).to_numpy(zero_copy_only=False).astype(np.int64)


def _list_column(col, name, where):
    """``col`` checked to be a list column without nulls; its flattened values."""
    pa, _ = _pa()
    if not (
        pa.types.is_list(col.type)
        or pa.types.is_large_list(col.type)
        or pa.types.is_fixed_size_list(col.type)
    ):
        raise BatchInputError(f"column {name!r}: expected a list column, got {col.type}")
    if col.null_count:
        r = int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
        raise BatchInputError(f"{where.row(r)}: {name} is null")
    return col.flatten()


def _numbers(flat, name, where, width=1, per_contact=True):
    """``flat`` (an Arrow array of numbers) as float64 numpy, checked for its type and for
    nulls (``width`` and ``per_contact`` as in :func:`_float_values`); no value check."""
    pa, _ = _pa()
    if not (pa.types.is_floating(flat.type) or pa.types.is_integer(flat.type)):
        raise BatchInputError(f"column {name!r}: expected numbers, got lists of {flat.type}")
    if flat.null_count:
        i = int(np.flatnonzero(flat.is_null().to_numpy(zero_copy_only=False))[0])
        raise BatchInputError(f"{where.value(i, width, per_contact)}: {name} has a null value")
    return flat.to_numpy(zero_copy_only=False).astype(np.float64, copy=False)


def _float_values(flat, name, where, width, per_contact=True):
    """``flat`` (an Arrow float array) as float64 numpy, checked for nulls and NaN / inf
    (``width`` values per contact, or per row when not ``per_contact``, for the name of
    a bad value's row and contact)."""
    x = _numbers(flat, name, where, width, per_contact)
    # A finite sum proves every value finite (inf and nan propagate) at a third of the
    # cost of isfinite + any; a sum that overflows is checked value by value.
    if not np.isfinite(np.sum(x)):
        bad = ~np.isfinite(x)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise BatchInputError(
                f"{where.value(i, width, per_contact)}: {name} is not finite ({x[i]})"
            )
    return x


def _check_rows(n_len, expected, text):
    """BatchInputError for the first row whose list length differs from ``expected``."""
    bad = np.flatnonzero(n_len != expected)
    if bad.size:
        r = int(bad[0])
        want = expected if np.ndim(expected) == 0 else expected[r]
        raise text(r, int(n_len[r]), int(want))


def _contacts(col, name, m, where):
    """(c, 3) float64 of a per-contact vector column, rows checked: m contacts each and
    3 numbers per contact."""
    outer = _list_column(col, name, where)

    def ragged_row(r, got, want):
        return BatchInputError(
            f"{where.row(r)}: ragged row, {name} has {got} contacts, positions has {want}"
        )

    _check_rows(_lengths(col), m, ragged_row)

    def ragged_contact(i, got, want):
        return BatchInputError(
            f"{where.value(i, 1)}: ragged row, {name} has {got} numbers, expected {want}"
        )

    if len(outer):
        _check_rows(_lengths(outer), 3, ragged_contact)
    if outer.null_count:
        i = int(np.flatnonzero(outer.is_null().to_numpy(zero_copy_only=False))[0])
        raise BatchInputError(f"{where.value(i, 1)}: {name} has a null contact")
    return _float_values(_list_column(outer, name, where), name, where, 3).reshape(-1, 3)


def _per_contact_list(col, name, m, where):
    """The flat values of a column of one number per contact, after checking that every
    row has m of them (a ragged row names its row)."""
    flat = _list_column(col, name, where)

    def ragged_row(r, got, want):
        return BatchInputError(
            f"{where.row(r)}: ragged row, {name} has {got} values, positions has {want} contacts"
        )

    _check_rows(_lengths(col), m, ragged_row)
    return flat


def _per_contact(col, name, m, where):
    """(c,) float64 of a column of one number per contact, rows checked: m values each."""
    return _float_values(_per_contact_list(col, name, m, where), name, where, 1)


def _model_values(name, x, where):
    """BatchInputError naming the row and contact of the first value of contact-model
    column ``name`` that :class:`flrs_core.Grasp` would refuse: below 0, above the
    magnitude limit (``max_normal_force`` may be inf: no ceiling)."""
    limit = MAGNITUDE_LIMIT
    bad = ~((x >= 0.0) & ((x <= limit) | ((name == "max_normal_force") & (x == np.inf))))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        want = (
            "a number >= 0 (inf for no ceiling)"
            if name == "max_normal_force"
            else ("a finite number >= 0")
        )
        raise BatchInputError(
            f"{where.value(i, 1)}: {name} is {float(x[i])!r}; expected {want}, at most {limit:g}"
        )


def read_chunk(batch, first_row) -> Chunk:
    """The arrays of one record batch (row ``first_row`` of the file is its first), every
    value checked; BatchInputError naming the row (and contact) of the first bad one."""
    names = batch.schema.names
    ids = batch.column(names.index("grasp_id")).to_numpy(zero_copy_only=False)
    pos = batch.column(names.index("positions"))
    where = _Where(first_row, ids, None)
    _list_column(pos, "positions", where)
    m = _lengths(pos)
    where.m = m
    P = _contacts(pos, "positions", m, where)
    N = _contacts(batch.column(names.index("normals")), "normals", m, where)
    mu = _per_contact(batch.column(names.index("friction")), "friction", m, where)
    s = None
    if "engagement" in names:
        s = _per_contact(batch.column(names.index("engagement")), "engagement", m, where)
    model = {}
    for name in MODEL_COLUMNS:
        if name in names:
            if name == "max_normal_force":  # inf (no ceiling) is a value here
                x = _per_contact_with_inf(batch.column(names.index(name)), name, m, where)
            else:
                x = _per_contact(batch.column(names.index(name)), name, m, where)
            _model_values(name, x, where)
            model[name] = x
    if "min_normal_force" in model and "max_normal_force" in model:
        lo, hi = model["min_normal_force"], model["max_normal_force"]
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            i = int(bad[0])
            raise BatchInputError(
                f"{where.value(i, 1)}: min_normal_force {float(lo[i])!r} N is above "
                f"max_normal_force {float(hi[i])!r} N"
            )
    wcol = batch.column(names.index("wrench"))
    flat = _list_column(wcol, "wrench", where)

    def ragged_wrench(r, got, want):
        return BatchInputError(
            f"{where.row(r)}: ragged row, wrench has {got} values, expected {want}"
        )

    _check_rows(_lengths(wcol), 6, ragged_wrench)
    Q = _float_values(flat, "wrench", where, 6, per_contact=False).reshape(-1, 6)
    return Chunk(ids, m, P, N, mu, s, Q, model)


def _per_contact_with_inf(col, name, m, where):
    """:func:`_per_contact` for a column where +inf is a value (NaN and -inf are not)."""
    x = _numbers(_per_contact_list(col, name, m, where), name, where)
    bad = np.isnan(x) | (x == -np.inf)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BatchInputError(f"{where.value(i, 1)}: {name} is not a number >= 0 ({x[i]})")
    return x


# ----------------------------------------------------------------------------------
# solving a chunk
# ----------------------------------------------------------------------------------
_GRASP = re.compile(r"\bgrasp (\d+)")


def _strings(values):
    """(pyarrow string array, int32 codes, categories) of a numpy unicode array with few
    distinct values: built from the codes, as ``pa.array`` on a unicode array converts
    value by value."""
    pa, _ = _pa()
    codes = np.zeros(len(values), np.int32)
    cats: list = []
    todo = np.arange(len(values))
    while todo.size:
        hit = values[todo] == values[todo[0]]
        codes[todo[hit]] = len(cats)
        cats.append(str(values[todo[0]]))
        todo = todo[~hit]
    return pa.array(cats, pa.string()).take(pa.array(codes)), codes, cats


def _row_min(a):
    """The minimum of each row of ``a`` (k, m): column by column, as numpy's reduction
    along a short last axis costs several times more."""
    out = a[:, 0].copy()
    for j in range(1, a.shape[1]):
        np.minimum(out, a[:, j], out=out)
    return out


#: The quantiles of the summary: p5, median, p95.
SUMMARY_QUANTILES = (0.05, 0.5, 0.95)
#: Mantissa bits a :class:`QuantileSketch` bucket keeps: the values in one bucket agree
#: to a relative 2**-13 (1.2e-4), finer than the summary's four printed digits.
SKETCH_BITS = 13


class QuantileSketch:
    """Quantiles of a stream of numbers >= 0, ``inf`` and ``-inf`` (a capacity's values;
    NaN is left out) in memory bounded by their spread, not their count.

    Each value is counted in the bucket of its float64 bit pattern's sign, exponent and
    top :data:`SKETCH_BITS` mantissa bits, an order-preserving key for values >= 0 (-inf
    has the key -1); a bucket stands for the middle of its range (0 for the bucket of 0,
    inf for inf), so a quantile is within a relative ``2**-SKETCH_BITS`` of numpy's
    linear one on the same values (between an infinite and another order statistic:
    the nearer of the two).  At most ``2**SKETCH_BITS`` buckets a power of two are used
    (16 bytes each: at most 4.4 MB for values spread over ten decades).  Counts add
    exactly, so chunks added in any order (the Dask run's) give the same quantiles.
    Other negative values raise ValueError."""

    _SHIFT = 52 - SKETCH_BITS
    _INF_KEY = int(np.array(np.inf).view(np.int64)) >> _SHIFT  # (the bucket of inf)

    def __init__(self):
        self.keys = np.zeros(0, np.int64)
        self.counts = np.zeros(0, np.int64)

    def add(self, values) -> None:
        """Count ``values`` (any shape; NaN left out)."""
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        v = v[~np.isnan(v)]
        if v.size == 0:
            return
        low = v == -np.inf
        v = v[~low]
        if v.size and v.min() < 0.0:
            raise ValueError(f"QuantileSketch counts values >= 0 and -inf, got {v.min()!r}")
        v = v + 0.0  # (-0.0 is 0.0)
        keys = np.concatenate([np.full(int(low.sum()), -1, np.int64), v.view(np.int64)])
        keys[keys > 0] >>= self._SHIFT
        keys, counts = np.unique(keys, return_counts=True)
        keys = np.concatenate([self.keys, keys])
        counts = np.concatenate([self.counts, counts])
        self.keys, where = np.unique(keys, return_inverse=True)
        # (float64 sums of counts are exact below 2**53)
        self.counts = np.bincount(where, weights=counts, minlength=len(self.keys)).astype(np.int64)

    @property
    def count(self) -> int:
        """How many values were counted."""
        return int(self.counts.sum())

    def _value(self, key):
        """The value a bucket stands for."""
        if key <= 0:
            return -math.inf if key < 0 else 0.0
        if key >= self._INF_KEY:
            return math.inf
        mid = np.int64((int(key) << self._SHIFT) | (1 << (self._SHIFT - 1)))
        return float(mid.view(np.float64))

    def quantiles(self, qs) -> list:
        """The ``qs`` quantiles (each in [0, 1]; numpy's linear definition on the
        buckets' values); NaN for each when nothing was counted."""
        n = self.count
        if n == 0:
            return [math.nan] * len(qs)
        cum = np.cumsum(self.counts)
        out = []
        for q in qs:
            r = float(q) * (n - 1)
            lo = math.floor(r)
            a = self._value(self.keys[np.searchsorted(cum, lo, side="right")])
            b = self._value(self.keys[np.searchsorted(cum, min(lo + 1, n - 1), side="right")])
            if r == lo or a == b:
                out.append(a)
            elif math.isinf(a) or math.isinf(b):
                out.append(a if r - lo < 0.5 else b)
            else:
                out.append(a + (r - lo) * (b - a))
        return out


def _result_columns(r, soft, capacity=False):
    """The output columns of one solve_many result ``r`` (k grasps of m contacts)."""
    k, m = r.forces.shape[:2]
    cols = {
        "status": r.status,
        "converged": r.converged,
        "iterations": r.iterations.astype(np.int64, copy=False),
        "residual": r.residual,
        "force_norm": np.sqrt(np.einsum("kij,kij->k", r.forces, r.forces)),
        "min_margin": _row_min(r.margins),
        "method": r.method,
        "forces": r.forces.reshape(k * m, 3),
    }
    if soft:
        cols["torques"] = r.torques.reshape(k * m)
    if capacity:
        cols["capacity"] = r.capacity
    return cols


#: Bytes a column's Parquet stream reads at a time.
READ_BUFFER = 1 << 22
#: Rows per :func:`solve_many` call within a chunk: its work arrays (about 190 bytes a
#: row at m = 4: forces, margins, torques and three info columns) are bounded by this,
#: not by the chunk; a block is 0.1-1 s of solving, so the
#: calls' fixed cost (~1 ms) does not show.
SOLVE_BLOCK = 32_768


def solve_chunk(chunk: Chunk, first_row, method="optimal", workers=None, **options):
    """solve_many on one chunk, rows grouped by their number of contacts and cut into
    blocks of at most :data:`SOLVE_BLOCK` rows (a chunk of one m and one block: views of
    the chunk, the result's own arrays).  Returns the output columns (dict of numpy
    arrays, one row per grasp; ``forces`` flat (c, 3), ``torques`` (c,) when the chunk has
    a ``torsional_friction`` column).  Rows are independent, so the blocks change no bit."""
    from .many import solve_many

    ids, m = chunk.ids, chunk.m
    n = len(m)
    soft = "torsional_friction" in chunk.model
    capacity = bool(options.get("capacity", False))

    def solve_rows(mm, rows, flat):
        """solve_many on rows ``rows`` (a slice or indices) of mm contacts, their contacts
        ``flat`` (the same kind)."""
        count = len(range(n)[rows]) if isinstance(rows, slice) else len(rows)

        def take(a, width=None):
            return a[flat].reshape((count, mm) + (() if width is None else (width,)))

        try:
            if mm < 2:
                raise FLRSInputError(
                    "positions", f"grasp 0: a grasp needs at least 2 contacts, got {mm}"
                )
            r = solve_many(
                take(chunk.positions, 3),
                take(chunk.normals, 3),
                take(chunk.friction),
                chunk.wrenches[rows],
                method=method,
                engagement=None if chunk.engagement is None else take(chunk.engagement),
                workers=workers,
                **{name: take(x) for name, x in chunk.model.items()},
                **options,
            )
        except FLRSInputError as exc:
            grasps = np.arange(n)[rows]
            text = _GRASP.sub(
                lambda g: _row_name(first_row, int(grasps[int(g.group(1))]), ids),
                str(exc),
                count=1,
            )
            raise BatchInputError(text) from None
        return _result_columns(r, soft, capacity)

    if n == 0:
        return _no_rows(soft, capacity=capacity)
    uniform = bool(m.min() == m.max())
    if uniform and n <= SOLVE_BLOCK:
        return solve_rows(int(m[0]), slice(None), slice(None))
    out = _no_rows(soft, n, int(m.sum()), capacity)
    if uniform:
        mm = int(m[0])
        parts = [
            (mm, slice(lo, min(n, lo + SOLVE_BLOCK)), slice(lo * mm, min(n, lo + SOLVE_BLOCK) * mm))
            for lo in range(0, n, SOLVE_BLOCK)
        ]
    else:
        starts = np.concatenate([[0], np.cumsum(m)[:-1]]).astype(np.int64)
        parts = []
        for mm in np.unique(m).tolist():
            rows_mm = np.flatnonzero(m == mm)
            for lo in range(0, len(rows_mm), SOLVE_BLOCK):
                rows = rows_mm[lo : lo + SOLVE_BLOCK]
                flat = (starts[rows][:, None] + np.arange(mm)[None, :]).reshape(-1)
                parts.append((mm, rows, flat))
    for mm, rows, flat in parts:
        cols = solve_rows(mm, rows, flat)
        for name, values in cols.items():
            if name in ("forces", "torques"):
                out[name][flat] = values
            else:
                out[name][rows] = values
        del cols
    return out


def _no_rows(soft, n=0, c=0, capacity=False):
    """The output columns of a chunk, zeros, for n rows of c contacts in all (the
    default: a chunk of no rows)."""
    out = {
        "status": np.zeros(n, "<U13"),
        "converged": np.zeros(n, bool),
        "iterations": np.zeros(n, np.int64),
        "residual": np.zeros(n),
        "force_norm": np.zeros(n),
        "min_margin": np.zeros(n),
        "method": np.zeros(n, "<U16"),
        "forces": np.zeros((c, 3)),
    }
    if soft:
        out["torques"] = np.zeros(c)
    if capacity:
        out["capacity"] = np.zeros(n)
    return out


def _output_table(ids, m, out):
    """The output Table of one chunk and its status counts ``{status: rows}``."""
    pa, _ = _pa()
    offsets = pa.array(np.concatenate([[0], np.cumsum(m)]).astype(np.int32))
    cols = {"grasp_id": pa.array(ids, pa.int64())}
    counts = {}
    for name in (
        "status",
        "converged",
        "iterations",
        "residual",
        "force_norm",
        "min_margin",
        "method",
    ):
        if out[name].dtype.kind == "U":
            cols[name], codes, cats = _strings(out[name])
            if name == "status":
                counts = dict(zip(cats, np.bincount(codes, minlength=len(cats)).tolist()))
        else:
            cols[name] = pa.array(out[name])
    cols["forces"] = pa.ListArray.from_arrays(
        offsets, pa.FixedSizeListArray.from_arrays(pa.array(out["forces"].reshape(-1)), 3)
    )
    if "torques" in out:
        cols["torques"] = pa.ListArray.from_arrays(offsets, pa.array(out["torques"]))
    if "capacity" in out:
        cols["capacity"] = pa.array(out["capacity"])
    return pa.table(cols), counts


# ----------------------------------------------------------------------------------
# the command
# ----------------------------------------------------------------------------------
def _empty_output(soft, capacity=False):
    """The output table of no rows (``soft``: with the ``torques`` column, ``capacity``:
    with the ``capacity`` column)."""
    no_rows = _no_rows(soft, capacity=capacity)
    return _output_table(np.zeros(0, np.int64), np.zeros(0, np.int64), no_rows)[0]


def _ahead(items):
    """The items of the iterator ``items``, each next one computed in a thread while the
    caller works on the current one (Parquet decoding and solve_many both release the
    GIL); one item ahead, so memory stays bounded by two chunks."""
    with ThreadPoolExecutor(1) as pool:
        pending = pool.submit(next, items, None)
        while True:
            item = pending.result()
            if item is None:
                return
            pending = pool.submit(next, items, None)
            yield item


def _group_chunks(src, group, first_row, chunk, columns, method, workers, options):
    """Solve row group ``group`` of ``src`` (its first row is ``first_row`` of the file),
    ``chunk`` rows at a time; yields ``(output table, status counts, summary values
    {"force_norm": of the converged rows, "capacity": of every row when asked}, seconds
    {"read", "solve", "convert"})`` per chunk ("read": the wait for the
    chunk, read and checked one ahead in a thread).  The single-process run and every
    Dask task cut the file into the same chunks, so their outputs are the same tables."""
    _, pq = _pa()

    def chunks():
        # a buffered stream, not pre_buffer (which holds the row group's compressed bytes:
        # 30-45 MB more at row groups of 200,000, and no faster; docs/design.md)
        f = pq.ParquetFile(str(src), pre_buffer=False, buffer_size=READ_BUFFER)
        done = first_row
        for batch in f.iter_batches(batch_size=chunk, row_groups=[group], columns=columns):
            data = read_chunk(batch, done)
            done += len(data.ids)
            yield data, done - len(data.ids)

    items = _ahead(chunks())
    while True:
        t0 = time.perf_counter()
        item = next(items, None)
        if item is None:
            return
        data, first = item
        t1 = time.perf_counter()
        out = solve_chunk(data, first, method, workers, **options)
        t2 = time.perf_counter()
        table, counts = _output_table(data.ids, data.m, out)
        values = {"force_norm": out["force_norm"][out["converged"]]}
        if "capacity" in out:
            values["capacity"] = out["capacity"]
        del data, out, item
        t3 = time.perf_counter()
        yield table, counts, values, {"read": t1 - t0, "solve": t2 - t1, "convert": t3 - t2}


def _solve_group(src, group, first_row, chunk, columns, method, threads, options):
    """A Dask task: :func:`_group_chunks` of one row group, as a list (``threads``: the
    ``workers`` of solve_many; Dask's ``map`` keeps the name ``workers`` for itself)."""
    return list(_group_chunks(src, group, first_row, chunk, columns, method, threads, options))


def _dask_results(client, src, plan, chunk, columns, method, options, n_workers):
    """The chunks of every row group, in file order, solved on the Dask ``client`` (one
    task per row group, ``workers=1`` inside each: the cluster's processes are the
    parallelism).  At most two tasks a worker are submitted ahead of the one the caller
    waits for, so the results waiting on the workers are bounded by that, not the file."""
    from collections import deque

    window = 2 * max(1, n_workers) + 1
    todo = iter(plan)
    pending: deque = deque()

    def submit():
        for g, r in todo:
            pending.append(
                client.submit(
                    _solve_group, str(src), g, r, chunk, columns, method, 1, options, pure=False
                )
            )
            return

    try:
        for _ in range(window):
            submit()
        while pending:
            fut = pending.popleft()
            submit()
            yield from fut.result()
            fut.release()
    finally:
        client.cancel(list(pending))


def _peak_rss_mb():
    """This process's peak resident memory [MB] (run on each Dask worker): VmHWM of
    /proc/self/status on Linux (``ru_maxrss`` survives exec there, so a child started by
    a large process would report its parent's peak), else ``ru_maxrss``."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:  # pragma: no cover - not Linux
        pass
    import resource  # pragma: no cover

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # pragma: no cover


#: Dask settings for the LocalCluster that ``--scheduler local`` starts (docs/design.md,
#: "flrs-batch on Dask"): the Nanny's MALLOC_TRIM_THRESHOLD_ is not passed to the
#: workers (set, it fixes glibc's mmap threshold, so every large array of a chunk is
#: mapped and faulted in afresh: 8-12 % more CPU per chunk), and the housekeeping that
#: polls many times a second (the statistical profiler every 10 ms, the event-loop tick
#: every 20 ms, the system and memory monitors) runs rarely or not at all: idle, it took
#: 0.14 of a core for two workers and the scheduler, a quarter of this job's share of a
#: busy 2-core machine.  OMP / MKL / OPENBLAS_NUM_THREADS=1 stay (one thread a worker).
LOCAL_CLUSTER_CONFIG = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
}


def _client(scheduler, n_workers):
    """A dask.distributed Client: ``"local"`` starts a LocalCluster of ``n_workers``
    processes (one thread each, :data:`LOCAL_CLUSTER_CONFIG`); anything else is a
    scheduler address."""
    try:
        import dask
        from dask.distributed import Client, LocalCluster
    except ModuleNotFoundError:  # pragma: no cover - depends on the install
        raise BatchInputError(
            "--scheduler needs dask.distributed; pip install 'flrs[dataset]'"
        ) from None
    if scheduler == "local":
        # The scheduler's HTTP server (health and metrics routes) starts even without a
        # dashboard, on port 8787 unless told: on any free loopback port instead, so a
        # second cluster on the machine (another run, a notebook's) is no conflict.
        with dask.config.set(LOCAL_CLUSTER_CONFIG):
            cluster = LocalCluster(
                n_workers=n_workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address="127.0.0.1:0",
            )
            return Client(cluster), cluster
    return Client(scheduler), None


def _warm_worker():
    """Run on each Dask worker before its first task: pyarrow imported and the kernels
    loaded (or compiled), so that the start-up is counted apart from the work.  Returns
    its seconds."""
    from .api import warmup

    t0 = time.perf_counter()
    _pa()
    warmup()
    return time.perf_counter() - t0


def _writer(pq, path, schema):
    """The output's ParquetWriter: dictionary encoding only for the two string columns
    (on float columns it is tried and abandoned chunk after chunk, a cost for nothing)."""
    return pq.ParquetWriter(str(path), schema, use_dictionary=["status", "method"])


def run_solve(
    src,
    dst,
    chunk=100_000,
    method="optimal",
    workers=None,
    progress=True,
    stream=None,
    scheduler=None,
    dask_workers=2,
    **options,
):
    """Solve the dataset ``src`` into ``dst``; returns the summary dict.  Raises
    BatchInputError (nothing written) for a bad dataset.  ``scheduler``: None (this
    process, ``workers`` threads), ``"local"`` (a LocalCluster of ``dask_workers``
    processes) or a Dask scheduler's address; the output is the same table either way."""
    _, pq = _pa()
    src, dst = Path(src), Path(dst)
    f = pq.ParquetFile(str(src))
    names = f.schema_arrow.names
    missing = [c for c in REQUIRED if c not in names]
    if missing:
        raise BatchInputError(
            f"{src}: missing column {missing[0]!r} (expected columns: "
            f"{', '.join(REQUIRED)}; optional: {', '.join(OPTIONAL)})"
        )
    columns = list(REQUIRED) + [c for c in OPTIONAL if c in names]
    total = f.metadata.num_rows
    plan, first = [], 0
    for g in range(f.metadata.num_row_groups):
        plan.append((g, first))
        first += f.metadata.row_group(g).num_rows
    tmp = dst.with_name(f".{dst.name}.partial-{os.getpid()}")
    t0 = time.perf_counter()
    seconds = {"read": 0.0, "solve": 0.0, "convert": 0.0, "write": 0.0}
    counts: dict = {}
    sketches = {"force_norm": QuantileSketch()}
    if options.get("capacity", False):
        sketches["capacity"] = QuantileSketch()
    done = 0
    writer = None
    client = cluster = None
    peaks: list = []
    # the writes run in a thread, each while the next chunk is solved
    write_pool = ThreadPoolExecutor(1)
    pending = None
    try:
        # start-up, counted apart: the cluster's processes and every process's kernels
        if scheduler is None:
            from .api import warmup

            warmup()
        else:
            client, cluster = _client(scheduler, dask_workers)
            client.run(_warm_worker)
        startup = time.perf_counter() - t0
        if scheduler is None:
            results = (
                item
                for g, r in plan
                for item in _group_chunks(src, g, r, chunk, columns, method, workers, options)
            )
        else:
            n = (
                len(client.scheduler_info(n_workers=-1)["workers"])
                if cluster is None
                else dask_workers
            )
            results = _dask_results(client, src, plan, chunk, columns, method, options, n)
        for table, chunk_counts, values, dt in results:
            for key, value in dt.items():
                seconds[key] += value
            tw = time.perf_counter()
            if pending is not None:
                pending.result()  # one write at a time, in order
            if writer is None:
                writer = _writer(pq, tmp, table.schema)
            done += table.num_rows
            pending = write_pool.submit(writer.write_table, table)
            del table
            seconds["write"] += time.perf_counter() - tw
            for st, c in chunk_counts.items():
                counts[st] = counts.get(st, 0) + c
            for name, sketch in sketches.items():
                sketch.add(values[name])
            if progress:
                el = time.perf_counter() - t0
                print(
                    f"\rflrs-batch: {done:,} / {total:,} grasps "
                    f"({100 * done / max(total, 1):.0f} %), {el:.1f} s",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
        if pending is not None:
            pending.result()
            pending = None
        if writer is None:  # an empty dataset: an empty output with the output schema
            empty = _empty_output("torsional_friction" in columns, "capacity" in sketches)
            writer = _writer(pq, tmp, empty.schema)
            writer.write_table(empty)
        writer.close()
        writer = None
        os.replace(tmp, dst)
        if client is not None:
            peaks = sorted(client.run(_peak_rss_mb).values())
    finally:
        if progress:
            print(file=sys.stderr)
        write_pool.shutdown(wait=True)  # a write under way ends before the file goes
        if writer is not None:
            writer.close()
        if tmp.exists():
            tmp.unlink()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    stream = sys.stdout if stream is None else stream
    wall = time.perf_counter() - t0
    q = sketches["force_norm"].quantiles(SUMMARY_QUANTILES)
    summary = {
        "grasps": done,
        "counts": counts,
        "norm_quantiles": q,
        "wall_s": wall,
        "startup_s": startup,
        "work_s": wall - startup,
        "solve_s": seconds["solve"],
        "seconds": seconds,
        "worker_peak_mb": peaks,
    }
    if "capacity" in sketches:
        summary["capacity_quantiles"] = sketches["capacity"].quantiles(SUMMARY_QUANTILES)
    where = "this process" if scheduler is None else f"dask {scheduler}"
    print(
        f"flrs-batch: {done:,} grasps in {wall:.2f} s ({done / max(wall, 1e-9):,.0f} "
        f"grasps/s; start-up {startup:.2f} s, then read {seconds['read']:.2f} s, "
        f"solve_many {seconds['solve']:.2f} s, "
        f"convert {seconds['convert']:.2f} s, write {seconds['write']:.2f} s; {where}) -> {dst}",
        file=stream,
    )
    print("status: " + ", ".join(f"{k} {v:,}" for k, v in sorted(counts.items())), file=stream)
    print(
        f"force norm [N] of converged rows: p5 {q[0]:.4g}, median {q[1]:.4g}, p95 {q[2]:.4g}",
        file=stream,
    )
    if "capacity" in sketches:
        c = summary["capacity_quantiles"]
        print(
            f"capacity (multiple of the row's wrench held) of every row: p5 {c[0]:.4g}, "
            f"median {c[1]:.4g}, p95 {c[2]:.4g}",
            file=stream,
        )
    if peaks:
        print(
            "peak memory per Dask worker [MB]: " + ", ".join(f"{p:.0f}" for p in peaks), file=stream
        )
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="flrs-batch", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    ps = sub.add_parser("solve", help="solve a dataset into a results file")
    ps.add_argument("input", type=Path)
    ps.add_argument("output", type=Path)
    ps.add_argument("--chunk", type=int, default=100_000, help="rows per chunk (memory)")
    ps.add_argument("--method", choices=("optimal", "flrs"), default="optimal")
    ps.add_argument("--workers", type=int, default=None, help="threads (default: all cores)")
    ps.add_argument("--cone-shift", type=float, default=None, help="exact solver's shift [N]")
    ps.add_argument("--quiet", action="store_true", help="no progress line")
    ps.add_argument(
        "--capacity",
        action="store_true",
        help="also the wrench capacity of every row (a column and its quantiles; "
        "computed grasp by grasp: far slower than the solve without force ceilings)",
    )
    ps.add_argument(
        "--scheduler",
        default=None,
        help="run on Dask: 'local' (a LocalCluster of processes) or a "
        "scheduler address such as tcp://host:8786",
    )
    ps.add_argument(
        "--dask-workers", type=int, default=2, help="processes of the local cluster (default 2)"
    )
    pg = sub.add_parser("generate", help="write a synthetic dataset")
    pg.add_argument("output", type=Path)
    pg.add_argument("--grasps", type=int, required=True)
    pg.add_argument("--contacts", type=int, default=4)
    pg.add_argument("--seed", type=int, default=0)
    pg.add_argument(
        "--model",
        action="store_true",
        help="with the contact-model columns (force bounds, torsional friction)",
    )
    args = p.parse_args(argv)
    try:
        if args.command == "generate":
            from .datasets import write_synthetic_parquet

            t0 = time.perf_counter()
            n = write_synthetic_parquet(
                args.output, args.grasps, args.contacts, args.seed, model=args.model
            )
            print(
                f"flrs-batch: wrote {n:,} synthetic grasps of {args.contacts} contacts to "
                f"{args.output} in {time.perf_counter() - t0:.1f} s"
            )
            return 0
        if args.chunk < 1:
            raise BatchInputError(f"--chunk must be >= 1, got {args.chunk}")
        opts: dict = {} if args.cone_shift is None else {"cone_shift": args.cone_shift}
        if args.capacity:
            opts["capacity"] = True
        run_solve(
            args.input,
            args.output,
            args.chunk,
            args.method,
            args.workers,
            progress=not args.quiet,
            scheduler=args.scheduler,
            dask_workers=args.dask_workers,
            **opts,
        )
    except (BatchInputError, FLRSInputError, OSError) as exc:
        print(f"flrs-batch: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

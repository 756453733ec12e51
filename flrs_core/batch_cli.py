"""``flrs-batch``: solve a grasp dataset (Parquet) chunk by chunk with :func:`solve_many`.

Input schema (one row per grasp; list columns for the contacts, m may differ by row)::

    grasp_id    int64
    positions   list<fixed_size_list<double, 3>> or list<list<double>>   m x 3 [m]
    normals     the same                                                 m x 3, inward
    friction    list<double>                                             m
    wrench      list<double> or fixed_size_list<double, 6>               6 [N, N m]
    engagement  list<double>, optional                                   m, in [0, 1]

all in the object frame.  Output (Parquet, the same row order)::

    grasp_id, status (str), converged (bool), iterations (int64), residual (double),
    force_norm (double, ||F|| [N]), min_margin (double [N]), method (str),
    forces list<fixed_size_list<double, 3>>  (m x 3 [N])

Usage::

    flrs-batch solve IN.parquet OUT.parquet [--chunk N] [--method optimal|flrs] [--workers N]
                     [--scheduler local|ADDRESS [--dask-workers N]]
    flrs-batch generate OUT.parquet --grasps K [--contacts M] [--seed S]

Memory is bounded by the chunk (``--chunk`` rows are read, solved and written at a
time).  A bad input (a missing column, a ragged row, a NaN, a grasp that
:class:`flrs_core.Grasp` refuses) stops the run with a one-line error naming the row
and exit code 2; the output is written to a temporary file that is renamed only when
every chunk is done, so nothing is ever written half.  A progress line goes to stderr,
a summary (counts by status, force-norm quantiles, time) to stdout.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

from .errors import FLRSInputError

# SCHEMA comes from the module __getattr__ below (pyarrow imported on first use).
__all__ = ["main", "SCHEMA", "REQUIRED", "table_from_arrays", "BatchInputError"]  # noqa: F822

#: Columns every input must have.
REQUIRED = ("grasp_id", "positions", "normals", "friction", "wrench")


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


def table_from_arrays(ids, positions, normals, friction, wrenches):
    """A pyarrow Table in the input schema from arrays: ``ids`` (k,), ``positions`` and
    ``normals`` (k, m, 3), ``friction`` (k, m), ``wrenches`` (k, 6)."""
    pa, _ = _pa()
    k, m = positions.shape[:2]
    offsets = pa.array(np.arange(0, k * m + 1, m, dtype=np.int32))

    def contacts(a):
        inner = pa.FixedSizeListArray.from_arrays(pa.array(a.reshape(-1)), 3)
        return pa.ListArray.from_arrays(offsets, inner)

    return pa.Table.from_arrays(
        [
            pa.array(ids, pa.int64()),
            contacts(positions),
            contacts(normals),
            pa.ListArray.from_arrays(offsets, pa.array(friction.reshape(-1))),
            pa.FixedSizeListArray.from_arrays(pa.array(wrenches.reshape(-1)), 6),
        ],
        schema=_schema(),
    )


# ----------------------------------------------------------------------------------
# reading a chunk
# ----------------------------------------------------------------------------------
def _row_name(first_row, r, ids):
    return f"row {first_row + r} (grasp_id {ids[r]})"


def _lengths(col):
    """Per-row list lengths of a list or fixed-size-list column (numpy int64)."""
    pa, _ = _pa()
    if pa.types.is_fixed_size_list(col.type):
        return np.full(len(col), col.type.list_size, dtype=np.int64)
    import pyarrow.compute as pc

    return pc.list_value_length(col).to_numpy(zero_copy_only=False).astype(np.int64)


def _values(col, name, first_row, ids):
    """The flat float64 values of a list column, checked for nulls and NaN / inf."""
    pa, _ = _pa()
    if not (
        pa.types.is_list(col.type)
        or pa.types.is_large_list(col.type)
        or pa.types.is_fixed_size_list(col.type)
    ):
        raise BatchInputError(f"column {name!r}: expected a list column, got {col.type}")
    if col.null_count:
        r = int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
        raise BatchInputError(f"{_row_name(first_row, r, ids)}: {name} is null")
    flat = col.flatten()
    return flat


def _float_values(flat, name, owner, first_row, ids):
    """``flat`` (a float array) as numpy; ``owner`` (n,) maps each value to its row."""
    if flat.null_count:
        i = int(np.flatnonzero(flat.is_null().to_numpy(zero_copy_only=False))[0])
        raise BatchInputError(
            f"{_row_name(first_row, int(owner[i]), ids)}: {name} has a null value"
        )
    x = flat.to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
    bad = ~np.isfinite(x)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BatchInputError(
            f"{_row_name(first_row, int(owner[i]), ids)}: {name} is not finite ({x[i]})"
        )
    return x


def _contacts(col, name, m, first_row, ids):
    """(n_contacts, 3) float64 of a per-contact vector column, rows checked: m contacts
    each and 3 numbers per contact."""
    outer = _values(col, name, first_row, ids)
    n_len = _lengths(col)
    bad = np.flatnonzero(n_len != m)
    if bad.size:
        r = int(bad[0])
        raise BatchInputError(
            f"{_row_name(first_row, r, ids)}: ragged row, {name} has "
            f"{n_len[r]} contacts, positions has {m[r]}"
        )
    owner = np.repeat(np.arange(len(m)), m)
    inner_len = _lengths(outer) if len(outer) else np.zeros(0, np.int64)
    bad = np.flatnonzero(inner_len != 3)
    if bad.size:
        r = int(owner[bad[0]])
        raise BatchInputError(
            f"{_row_name(first_row, r, ids)}: ragged row, {name} of "
            f"contact {int(bad[0]) - int(np.sum(m[:r]))} has "
            f"{inner_len[bad[0]]} numbers, expected 3"
        )
    if outer.null_count:
        i = int(np.flatnonzero(outer.is_null().to_numpy(zero_copy_only=False))[0])
        raise BatchInputError(
            f"{_row_name(first_row, int(owner[i]), ids)}: {name} has a null contact"
        )
    x = _float_values(outer.flatten(), name, np.repeat(owner, 3), first_row, ids)
    return x.reshape(-1, 3)


def _per_contact(col, name, m, first_row, ids):
    flat = _values(col, name, first_row, ids)
    n_len = _lengths(col)
    bad = np.flatnonzero(n_len != m)
    if bad.size:
        r = int(bad[0])
        raise BatchInputError(
            f"{_row_name(first_row, r, ids)}: ragged row, {name} has "
            f"{n_len[r]} values, positions has {m[r]} contacts"
        )
    return _float_values(flat, name, np.repeat(np.arange(len(m)), m), first_row, ids)


def read_chunk(batch, first_row):
    """Arrays of one record batch: ``(ids, m (n,), P (c, 3), N (c, 3), mu (c,), s (c,) or
    None, Q (n, 6))``, c the chunk's contacts; BatchInputError naming the row."""
    names = batch.schema.names
    ids = batch.column(names.index("grasp_id")).to_numpy(zero_copy_only=False)
    pos = batch.column(names.index("positions"))
    _values(pos, "positions", first_row, ids)
    m = _lengths(pos)
    P = _contacts(pos, "positions", m, first_row, ids)
    N = _contacts(batch.column(names.index("normals")), "normals", m, first_row, ids)
    mu = _per_contact(batch.column(names.index("friction")), "friction", m, first_row, ids)
    s = None
    if "engagement" in names:
        s = _per_contact(batch.column(names.index("engagement")), "engagement", m, first_row, ids)
    wcol = batch.column(names.index("wrench"))
    flat = _values(wcol, "wrench", first_row, ids)
    wl = _lengths(wcol)
    bad = np.flatnonzero(wl != 6)
    if bad.size:
        r = int(bad[0])
        raise BatchInputError(
            f"{_row_name(first_row, r, ids)}: ragged row, wrench has {wl[r]} values, expected 6"
        )
    Q = _float_values(flat, "wrench", np.repeat(np.arange(len(m)), 6), first_row, ids).reshape(
        -1, 6
    )
    return ids, m, P, N, mu, s, Q


# ----------------------------------------------------------------------------------
# solving a chunk
# ----------------------------------------------------------------------------------
_GRASP = re.compile(r"\bgrasp (\d+)")


def solve_chunk(ids, m, P, N, mu, s, Q, first_row, method="optimal", workers=None, **options):
    """solve_many on one chunk, rows grouped by their number of contacts.  Returns the
    output columns (dict of numpy arrays; ``forces`` flat (c, 3))."""
    from .many import solve_many

    n = len(m)
    starts = np.concatenate([[0], np.cumsum(m)[:-1]]).astype(np.int64)
    out = {
        "status": np.empty(n, dtype="<U13"),
        "converged": np.zeros(n, bool),
        "iterations": np.zeros(n, np.int64),
        "residual": np.zeros(n),
        "force_norm": np.zeros(n),
        "min_margin": np.zeros(n),
        "method": np.empty(n, dtype="<U16"),
        "forces": np.zeros((int(m.sum()), 3)),
    }
    for mm in np.unique(m).tolist():
        rows = np.flatnonzero(m == mm)
        idx = starts[rows][:, None] + np.arange(mm)[None, :]
        eng = None if s is None else s[idx]
        try:
            if mm < 2:
                raise FLRSInputError(
                    "positions", f"grasp 0: a grasp needs at least 2 contacts, got {mm}"
                )
            r = solve_many(
                P[idx],
                N[idx],
                mu[idx],
                Q[rows],
                method=method,
                engagement=eng,
                workers=workers,
                **options,
            )
        except FLRSInputError as exc:
            text = _GRASP.sub(
                # called at once, inside this iteration
                lambda g: _row_name(first_row, int(rows[int(g.group(1))]), ids),  # noqa: B023
                str(exc),
                count=1,
            )
            raise BatchInputError(text) from None
        out["status"][rows] = r.status
        out["converged"][rows] = r.converged
        out["iterations"][rows] = r.iterations
        out["residual"][rows] = r.residual
        out["force_norm"][rows] = np.sqrt(np.sum(r.forces * r.forces, axis=(1, 2)))
        out["min_margin"][rows] = r.margins.min(axis=1)
        out["method"][rows] = r.method
        out["forces"][idx.reshape(-1)] = r.forces.reshape(-1, 3)
    return out


def _output_table(ids, m, out):
    pa, _ = _pa()
    offsets = pa.array(np.concatenate([[0], np.cumsum(m)]).astype(np.int32))
    forces = pa.ListArray.from_arrays(
        offsets, pa.FixedSizeListArray.from_arrays(pa.array(out["forces"].reshape(-1)), 3)
    )
    cols = {"grasp_id": pa.array(ids, pa.int64())}
    for name in (
        "status",
        "converged",
        "iterations",
        "residual",
        "force_norm",
        "min_margin",
        "method",
    ):
        cols[name] = pa.array(out[name])
    cols["forces"] = forces
    return pa.table(cols)


# ----------------------------------------------------------------------------------
# the command
# ----------------------------------------------------------------------------------
def _empty_output():
    return _output_table(
        np.zeros(0, np.int64),
        np.zeros(0, np.int64),
        {
            "status": np.zeros(0, "<U13"),
            "converged": np.zeros(0, bool),
            "iterations": np.zeros(0, np.int64),
            "residual": np.zeros(0),
            "force_norm": np.zeros(0),
            "min_margin": np.zeros(0),
            "method": np.zeros(0, "<U16"),
            "forces": np.zeros((0, 3)),
        },
    )


def _group_chunks(src, group, first_row, chunk, columns, method, workers, options):
    """Solve row group ``group`` of ``src`` (its first row is ``first_row`` of the file),
    ``chunk`` rows at a time; yields ``(output table, status counts, norms of converged
    rows, solve seconds)`` per chunk.  The single-process run and every Dask task cut
    the file into the same chunks, so their outputs are the same tables."""
    _, pq = _pa()
    f = pq.ParquetFile(str(src))
    done = first_row
    for batch in f.iter_batches(batch_size=chunk, row_groups=[group], columns=columns):
        ids, m, P, N, mu, s, Q = read_chunk(batch, done)
        t1 = time.perf_counter()
        out = solve_chunk(ids, m, P, N, mu, s, Q, done, method, workers, **options)
        dt = time.perf_counter() - t1
        counts = {str(st): int(c) for st, c in zip(*np.unique(out["status"], return_counts=True))}
        yield _output_table(ids, m, out), counts, out["force_norm"][out["converged"]], dt
        done += len(ids)


def _solve_group(src, group, first_row, chunk, columns, method, threads, options):
    """A Dask task: :func:`_group_chunks` of one row group, as a list (``threads``: the
    ``workers`` of solve_many; Dask's ``map`` keeps the name ``workers`` for itself)."""
    return list(_group_chunks(src, group, first_row, chunk, columns, method, threads, options))


def _dask_results(client, src, plan, chunk, columns, method, options):
    """The chunks of every row group, in file order, solved on the Dask ``client`` (one
    task per row group, ``workers=1`` inside each: the cluster's processes are the
    parallelism)."""
    futures = client.map(
        _solve_group,
        [str(src)] * len(plan),
        [g for g, _ in plan],
        [r for _, r in plan],
        chunk=chunk,
        columns=columns,
        method=method,
        threads=1,
        options=options,
        pure=False,
    )
    try:
        for fut in futures:
            yield from fut.result()
            fut.release()
    finally:
        client.cancel(futures)


def _peak_rss_mb():
    """This process's peak resident memory [MB] (run on each Dask worker)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _client(scheduler, n_workers):
    """A dask.distributed Client: ``"local"`` starts a LocalCluster of ``n_workers``
    processes (one thread each); anything else is a scheduler address."""
    try:
        from dask.distributed import Client, LocalCluster
    except ModuleNotFoundError:  # pragma: no cover - depends on the install
        raise BatchInputError(
            "--scheduler needs dask.distributed; pip install 'flrs[dataset]'"
        ) from None
    if scheduler == "local":
        cluster = LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
        return Client(cluster), cluster
    return Client(scheduler), None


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
            f"{', '.join(REQUIRED)}; optional: engagement)"
        )
    columns = list(REQUIRED) + (["engagement"] if "engagement" in names else [])
    total = f.metadata.num_rows
    plan, first = [], 0
    for g in range(f.metadata.num_row_groups):
        plan.append((g, first))
        first += f.metadata.row_group(g).num_rows
    tmp = dst.with_name(f".{dst.name}.partial-{os.getpid()}")
    t0 = time.perf_counter()
    solve_time = 0.0
    counts: dict = {}
    norms = []
    done = 0
    writer = None
    client = cluster = None
    peaks: list = []
    try:
        if scheduler is None:
            results = (
                item
                for g, r in plan
                for item in _group_chunks(src, g, r, chunk, columns, method, workers, options)
            )
        else:
            client, cluster = _client(scheduler, dask_workers)
            results = _dask_results(client, src, plan, chunk, columns, method, options)
        for table, chunk_counts, chunk_norms, dt in results:
            solve_time += dt
            if writer is None:
                writer = pq.ParquetWriter(str(tmp), table.schema)
            writer.write_table(table)
            for st, c in chunk_counts.items():
                counts[st] = counts.get(st, 0) + c
            norms.append(chunk_norms)
            done += table.num_rows
            if progress:
                el = time.perf_counter() - t0
                print(
                    f"\rflrs-batch: {done:,} / {total:,} grasps "
                    f"({100 * done / max(total, 1):.0f} %), {el:.1f} s",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
        if writer is None:  # an empty dataset: an empty output with the output schema
            empty = _empty_output()
            writer = pq.ParquetWriter(str(tmp), empty.schema)
            writer.write_table(empty)
        writer.close()
        writer = None
        os.replace(tmp, dst)
        if client is not None:
            peaks = sorted(client.run(_peak_rss_mb).values())
    finally:
        if progress:
            print(file=sys.stderr)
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
    allnorms = np.concatenate(norms) if norms else np.zeros(0)
    q = np.quantile(allnorms, [0.05, 0.5, 0.95]).tolist() if allnorms.size else [float("nan")] * 3
    summary = {
        "grasps": done,
        "counts": counts,
        "norm_quantiles": q,
        "wall_s": wall,
        "solve_s": solve_time,
        "worker_peak_mb": peaks,
    }
    where = "this process" if scheduler is None else f"dask {scheduler}"
    print(
        f"flrs-batch: {done:,} grasps in {wall:.2f} s ({done / max(wall, 1e-9):,.0f} "
        f"grasps/s; solve_many {solve_time:.2f} s; {where}) -> {dst}",
        file=stream,
    )
    print("status: " + ", ".join(f"{k} {v:,}" for k, v in sorted(counts.items())), file=stream)
    print(
        f"force norm [N] of converged rows: p5 {q[0]:.4g}, median {q[1]:.4g}, p95 {q[2]:.4g}",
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
    args = p.parse_args(argv)
    try:
        if args.command == "generate":
            from .datasets import write_synthetic_parquet

            t0 = time.perf_counter()
            n = write_synthetic_parquet(args.output, args.grasps, args.contacts, args.seed)
            print(
                f"flrs-batch: wrote {n:,} synthetic grasps of {args.contacts} contacts to "
                f"{args.output} in {time.perf_counter() - t0:.1f} s"
            )
            return 0
        if args.chunk < 1:
            raise BatchInputError(f"--chunk must be >= 1, got {args.chunk}")
        opts = {} if args.cone_shift is None else {"cone_shift": args.cone_shift}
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

"""``flrs-batch`` on a synthetic Parquet dataset: issue #15's dataset floors.

One run (same data, same workers):

* ``solve_many`` on the whole dataset held in memory (numpy arrays read beforehand);
* ``flrs-batch solve`` end to end (read, check, solve, write) in a child process, its
  wall time (``run_solve``'s) against that: floor 1.5x;
* the same with ``--scheduler local`` (a LocalCluster of two worker processes, one
  thread each) against the single-process run: floor 1.3x, on the work after the
  start-up (the cluster's processes, each process's kernels: counted apart and printed,
  with the ratio of the whole walls beside it); peak memory per worker;
* the single-process run's peak RSS at two chunk sizes (each its own child process:
  the timed run and one at ``--memory-chunk``), and at ``--memory-chunk`` on a second
  dataset of a quarter of the rows (the same row groups): memory bounded by the chunk,
  not the dataset (floors: the peak above the child's import baseline at the two
  dataset sizes within ``MEMORY_SAME`` of each other, and at the smaller chunk under a
  quarter of the dataset's size in memory).

The dataset is written under ``--dir`` (default /tmp) and deleted at the end.  Each
floor prints as ``floor ...: met`` or ``NOT met`` with its figures; exit 0 (``--strict``:
1 when a floor is not met).  On a shared machine every time moves with the load; the
load average is printed before and after.

Run: ``python benchmarks/bench_batch.py [--grasps 2000000] [--chunk 100000] [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

import numpy as np  # noqa: E402

#: Floors of issue #15.
FLOOR_END_TO_END = 1.5
FLOOR_DASK = 1.3
FLOOR_MEMORY_SHARE = 0.25
#: Two peaks (above the baseline) count as equal within this share of the larger, or 15 MB.
MEMORY_SAME = 0.10


def _load():
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def _child(args) -> int:
    """Run ``run_solve`` once in this (fresh) process; print one JSON line with its summary,
    the import baseline and the peak RSS [MB]."""
    import flrs_core
    from flrs_core.batch_cli import _peak_rss_mb, run_solve

    flrs_core.warmup()
    import pyarrow.parquet  # noqa: F401  (part of the baseline, as in the command)

    if args.scheduler:
        import dask.distributed  # noqa: F401

    base = _peak_rss_mb()
    summary = run_solve(
        args.src,
        args.dst,
        chunk=args.chunk,
        workers=args.workers,
        progress=False,
        stream=open(os.devnull, "w"),
        scheduler=args.scheduler,
        dask_workers=2,
    )
    summary["baseline_mb"] = base
    summary["peak_mb"] = _peak_rss_mb()
    print("RESULT " + json.dumps(summary))
    return 0


def _run_child(src, dst, chunk, workers, scheduler=None):
    cmd = [sys.executable, os.path.abspath(__file__), "--child", "--src", src, "--dst", dst]
    cmd += ["--chunk", str(chunk), "--workers", str(workers)]
    if scheduler:
        cmd += ["--scheduler", scheduler]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    total = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"bench_batch: child failed:\n{out.stdout[-2000:]}{out.stderr[-3000:]}")
    line = [x for x in out.stdout.splitlines() if x.startswith("RESULT ")][-1]
    summary = json.loads(line[len("RESULT ") :])
    summary["process_s"] = total
    return summary


def _in_memory(src):
    """The dataset as numpy arrays (k, m, 3), (k, m, 3), (k, m), (k, 6)."""
    import pyarrow.parquet as pq

    from flrs_core.batch_cli import read_chunk

    f = pq.ParquetFile(src)
    parts = [read_chunk(b, 0) for b in f.iter_batches(batch_size=1 << 20)]
    m = int(parts[0][1][0])
    P = np.concatenate([p[2] for p in parts]).reshape(-1, m, 3)
    N = np.concatenate([p[3] for p in parts]).reshape(-1, m, 3)
    mu = np.concatenate([p[4] for p in parts]).reshape(-1, m)
    Q = np.concatenate([p[6] for p in parts])
    return P, N, mu, Q


def _verdict(name, ok, figures):
    print(f"floor {name}: {'met' if ok else 'NOT met'} ({figures})")
    return ok


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--grasps", type=int, default=2_000_000)
    p.add_argument("--contacts", type=int, default=4)
    p.add_argument("--chunk", type=int, default=100_000, help="rows per chunk of the timed runs")
    p.add_argument(
        "--memory-chunk",
        type=int,
        default=25_000,
        help="the second chunk size of the peak-RSS runs (the first: --chunk)",
    )
    p.add_argument("--workers", type=int, default=None, help="threads (default: all cores)")
    p.add_argument("--dir", default="/tmp", help="where the dataset is written (deleted after)")
    p.add_argument("--no-dask", action="store_true", help="skip the Dask run")
    p.add_argument("--quick", action="store_true", help="20,000 grasps (seconds; for tests)")
    p.add_argument("--strict", action="store_true", help="exit 1 when a floor is not met")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--src", help=argparse.SUPPRESS)
    p.add_argument("--dst", help=argparse.SUPPRESS)
    p.add_argument("--scheduler", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        return _child(args)

    import flrs_core
    from flrs_core import solve_many
    from flrs_core.datasets import write_synthetic_parquet
    from flrs_core.many import default_workers

    if args.quick:
        args.grasps, args.chunk, args.memory_chunk = 20_000, 5_000, 1_000
    workers = args.workers or default_workers()
    small, large = sorted((args.memory_chunk, args.chunk))
    k = args.grasps
    flrs_core.warmup()
    print(
        f"bench_batch: {k:,} grasps, m = {args.contacts}, chunk {args.chunk:,}, "
        f"{workers} workers, {os.cpu_count()} cores; {_load()}"
    )
    tmp = tempfile.mkdtemp(prefix="flrs-bench-batch-", dir=args.dir)
    ok = True
    try:
        src = os.path.join(tmp, "grasps.parquet")
        t0 = time.perf_counter()
        row_group = 200_000 if not args.quick else 5_000
        write_synthetic_parquet(src, k, args.contacts, seed=1, chunk=row_group)
        size_mb = os.path.getsize(src) / 1e6
        print(f"generated {src}: {size_mb:.0f} MB in {time.perf_counter() - t0:.1f} s")

        t0 = time.perf_counter()
        P, N, mu, Q = _in_memory(src)
        data_mb = sum(a.nbytes for a in (P, N, mu, Q)) / 2**20
        print(f"read into memory: {data_mb:.0f} MB of arrays in {time.perf_counter() - t0:.1f} s")
        t0 = time.perf_counter()
        solve_many(P, N, mu, Q, workers=workers)
        mem_s = time.perf_counter() - t0
        del P, N, mu, Q

        one = _run_child(src, os.path.join(tmp, "one.parquet"), args.chunk, workers)
        dask = None
        if not args.no_dask:
            dask = _run_child(
                src, os.path.join(tmp, "dask.parquet"), args.chunk, workers, scheduler="local"
            )
            import pyarrow.parquet as pq

            same = pq.read_table(os.path.join(tmp, "one.parquet")).equals(
                pq.read_table(os.path.join(tmp, "dask.parquet"))
            )
            os.unlink(os.path.join(tmp, "dask.parquet"))
        os.unlink(os.path.join(tmp, "one.parquet"))
        rss = {args.chunk: one}
        other = args.memory_chunk
        rss[other] = _run_child(src, os.path.join(tmp, "m.parquet"), other, workers)
        os.unlink(os.path.join(tmp, "m.parquet"))
        quarter = os.path.join(tmp, "quarter.parquet")
        write_synthetic_parquet(quarter, k // 4, args.contacts, seed=2, chunk=row_group)
        rss_quarter = _run_child(quarter, os.path.join(tmp, "q.parquet"), other, workers)
        os.unlink(os.path.join(tmp, "q.parquet"))

        print()
        print("| run | wall s | grasps/s | solve_many s | peak RSS MB | process s |")
        print("|---|---|---|---|---|---|")
        print(f"| solve_many, in memory | {mem_s:.2f} | {k / mem_s:,.0f} | {mem_s:.2f} | | |")

        def row(name, s):
            print(
                f"| {name} | {s['wall_s']:.2f} | {k / s['wall_s']:,.0f} | {s['solve_s']:.2f} "
                f"| {s['peak_mb']:.0f} | {s['process_s']:.1f} |"
            )

        row(f"flrs-batch, chunk {args.chunk:,}", one)
        where = ", ".join(f"{key} {value:.2f}" for key, value in one["seconds"].items())
        if dask:
            row("flrs-batch --scheduler local (2 procs), client", dask)
        row(f"flrs-batch, chunk {other:,} (memory)", rss[other])
        row(f"flrs-batch, chunk {other:,}, {k // 4:,} grasps (memory)", rss_quarter)
        print()
        print(f"single-process run, seconds (waits of the main thread): {where}")
        r1 = one["wall_s"] / mem_s
        ok &= _verdict(
            f"flrs-batch end to end <= {FLOOR_END_TO_END}x solve_many in memory",
            r1 <= FLOOR_END_TO_END,
            f"{one['wall_s']:.2f} s / {mem_s:.2f} s = {r1:.2f}x; "
            f"read+check+write {one['wall_s'] - one['solve_s']:.2f} s",
        )
        if dask:
            r2 = dask["work_s"] / one["work_s"]
            whole = dask["wall_s"] / one["wall_s"]
            peaks = ", ".join(f"{x:.0f}" for x in dask["worker_peak_mb"])
            ok &= _verdict(
                f"Dask local (2 worker processes) <= {FLOOR_DASK}x the single-process run",
                r2 <= FLOOR_DASK,
                f"after start-up {dask['work_s']:.2f} s / {one['work_s']:.2f} s = {r2:.2f}x; "
                f"start-up {dask['startup_s']:.2f} s / {one['startup_s']:.2f} s; whole walls "
                f"{whole:.2f}x; peak RSS per worker {peaks} MB; client {dask['peak_mb']:.0f} MB",
            )
            ok &= _verdict("Dask output identical to the single-process output", same, str(same))
        inc = {c: rss[c]["peak_mb"] - rss[c]["baseline_mb"] for c in (small, large)}
        slope = (inc[large] - inc[small]) * 2**20 / max(large - small, 1)
        ok &= _verdict(
            f"memory bounded by the chunk (peak above baseline at chunk {small:,} "
            f"< {FLOOR_MEMORY_SHARE:g} x the dataset in memory)",
            inc[small] < FLOOR_MEMORY_SHARE * data_mb,
            f"chunk {small:,}: +{inc[small]:.0f} MB, chunk {large:,}: +{inc[large]:.0f} MB "
            f"(baseline {rss[small]['baseline_mb']:.0f} MB; {slope:,.0f} bytes per chunk row); "
            f"dataset {data_mb:.0f} MB in memory, {size_mb:.0f} MB on disk",
        )
        inc_q = rss_quarter["peak_mb"] - rss_quarter["baseline_mb"]
        gap = abs(inc[other] - inc_q)
        ok &= _verdict(
            f"memory independent of the dataset (peak above baseline at chunk {other:,}, "
            f"{k:,} and {k // 4:,} grasps, within {MEMORY_SAME:.0%} or 15 MB)",
            gap <= max(MEMORY_SAME * max(inc[other], inc_q), 15.0),
            f"+{inc[other]:.0f} MB and +{inc_q:.0f} MB",
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"bench_batch: done; {_load()}")
    return 1 if (args.strict and not ok) else 0


if __name__ == "__main__":
    raise SystemExit(main())

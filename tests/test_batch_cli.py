"""flrs-batch: Parquet in and out, chunk by chunk, the same answers as solve_many in memory,
and bad datasets refused with the row named and nothing written."""

from __future__ import annotations

import io
import pathlib
import subprocess
import sys

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

from flrs_core import Grasp, solve, solve_many  # noqa: E402
from flrs_core.batch_cli import (  # noqa: E402
    MODEL_COLUMNS,
    SKETCH_BITS,
    QuantileSketch,
    main,
    read_chunk,
    run_solve,
    table_from_arrays,
)
from flrs_core.datasets import synthetic_grasps, write_synthetic_parquet  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _table(k, m, seed, first_id=0):
    d = synthetic_grasps(k, m, seed=seed)
    ids = np.arange(first_id, first_id + k, dtype=np.int64)
    return d, table_from_arrays(ids, d.positions, d.normals, d.friction, d.wrenches)


def _solve(tmp_path, table, *extra):
    src, dst = tmp_path / "in.parquet", tmp_path / "out.parquet"
    pq.write_table(table, src)
    code = main(["solve", str(src), str(dst), "--quiet", *extra])
    return code, dst


def test_generate_then_solve_equals_solve_many_in_memory(tmp_path, capsys):
    src, dst = tmp_path / "g.parquet", tmp_path / "r.parquet"
    assert main(["generate", str(src), "--grasps", "700", "--contacts", "4", "--seed", "3"]) == 0
    assert main(["solve", str(src), str(dst), "--chunk", "128", "--quiet"]) == 0
    summary = capsys.readouterr().out
    assert "700 grasps" in summary and "status:" in summary and "median" in summary
    table = pq.read_table(src)
    c = read_chunk(table.combine_chunks().to_batches()[0], 0)
    assert c.engagement is None and c.model == {}
    ref = solve_many(
        c.positions.reshape(-1, 4, 3),
        c.normals.reshape(-1, 4, 3),
        c.friction.reshape(-1, 4),
        c.wrenches,
    )
    out = pq.read_table(dst)
    assert out.column("grasp_id").to_pylist() == list(range(700))
    assert out.column("status").to_pylist() == ref.status.tolist()
    forces = np.array(out.column("forces").to_pylist())
    np.testing.assert_array_equal(forces, ref.forces)
    np.testing.assert_array_equal(out.column("iterations").to_numpy(), ref.iterations)
    np.testing.assert_array_equal(out.column("min_margin").to_numpy(), ref.margins.min(axis=1))
    counts = {st: ref.status.tolist().count(st) for st in set(ref.status.tolist())}
    for st, c in counts.items():
        assert f"{st} {c:,}" in summary


def test_rows_with_different_contact_counts(tmp_path):
    d3, t3 = _table(50, 3, seed=1)
    d6, t6 = _table(40, 6, seed=2, first_id=50)
    code, dst = _solve(tmp_path, pa.concat_tables([t3, t6]), "--chunk", "64")
    assert code == 0
    out = pq.read_table(dst)
    r3 = solve_many(d3.positions, d3.normals, d3.friction, d3.wrenches)
    r6 = solve_many(d6.positions, d6.normals, d6.friction, d6.wrenches)
    assert out.column("status").to_pylist() == r3.status.tolist() + r6.status.tolist()
    forces = out.column("forces").to_pylist()
    np.testing.assert_array_equal(np.array(forces[:50]), r3.forces)
    np.testing.assert_array_equal(np.array(forces[50:]), r6.forces)


def test_missing_column_is_named_and_nothing_written(tmp_path, capsys):
    _, t = _table(20, 4, seed=1)
    code, dst = _solve(tmp_path, t.drop_columns(["normals"]))
    assert code == 2
    err = capsys.readouterr().err
    assert "missing column 'normals'" in err
    assert not dst.exists()


def _with_column(table, name, values):
    i = table.schema.get_field_index(name)
    return table.set_column(i, name, pa.array(values))


def test_ragged_row_is_named(tmp_path, capsys):
    _, t = _table(30, 4, seed=1)
    friction = t.column("friction").to_pylist()
    friction[17] = friction[17][:3]
    code, dst = _solve(tmp_path, _with_column(t, "friction", friction))
    assert code == 2
    err = capsys.readouterr().err
    assert "row 17 (grasp_id 17)" in err and "ragged" in err and "friction" in err
    assert not dst.exists()
    positions = t.column("positions").to_pylist()
    positions[5][2] = positions[5][2][:2]
    code, dst = _solve(tmp_path, _with_column(t, "positions", positions))
    assert code == 2
    err = capsys.readouterr().err
    assert "row 5 (grasp_id 5)" in err and "contact 2" in err


def test_nan_in_a_late_chunk_names_the_row_and_leaves_no_output(tmp_path, capsys):
    _, t = _table(400, 4, seed=1)
    positions = t.column("positions").to_pylist()
    positions[300][1][0] = float("nan")
    code, dst = _solve(tmp_path, _with_column(t, "positions", positions), "--chunk", "128")
    assert code == 2
    err = capsys.readouterr().err
    assert "row 300 (grasp_id 300)" in err and "not finite" in err
    assert not dst.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.parquet"]  # no partial file


def test_a_grasp_that_grasp_refuses_is_named_by_row(tmp_path, capsys):
    _, t = _table(60, 4, seed=1)
    positions = t.column("positions").to_pylist()
    positions[42][1] = list(positions[42][0])  # two coincident contacts
    code, dst = _solve(tmp_path, _with_column(t, "positions", positions), "--chunk", "25")
    assert code == 2
    err = capsys.readouterr().err
    assert "row 42 (grasp_id 42)" in err and "coincide" in err
    assert not dst.exists()


@pytest.mark.timeout(300)
def test_dask_local_cluster_gives_the_single_process_output(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    from flrs_core.datasets import write_synthetic_parquet

    src = tmp_path / "g.parquet"
    write_synthetic_parquet(src, 900, 4, seed=5, chunk=300)  # 3 row groups: 3 tasks
    one, dask = tmp_path / "one.parquet", tmp_path / "dask.parquet"
    assert main(["solve", str(src), str(one), "--chunk", "128", "--quiet"]) == 0
    assert (
        main(
            [
                "solve",
                str(src),
                str(dask),
                "--chunk",
                "128",
                "--quiet",
                "--scheduler",
                "local",
                "--dask-workers",
                "2",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "dask local" in text and "peak memory per Dask worker" in text
    norm_lines = [line for line in text.splitlines() if line.startswith("force norm")]
    assert len(norm_lines) == 2 and norm_lines[0] == norm_lines[1]  # the same quantiles
    a, b = pq.read_table(one), pq.read_table(dask)
    assert a.num_rows == 900 and a.equals(b)
    assert (
        pq.ParquetFile(one).metadata.num_row_groups == pq.ParquetFile(dask).metadata.num_row_groups
    )
    # a bad row in a task: the same one-line error, nothing written
    t = pq.read_table(src)
    positions = t.column("positions").to_pylist()
    positions[650][0][2] = float("nan")
    bad = tmp_path / "bad.parquet"
    pq.write_table(_with_column(t, "positions", positions), bad, row_group_size=300)
    out = tmp_path / "bad_out.parquet"
    assert main(["solve", str(bad), str(out), "--quiet", "--scheduler", "local"]) == 2
    err = capsys.readouterr().err
    assert "row 650 (grasp_id 650)" in err and "not finite" in err
    assert not out.exists()


def test_console_script_is_installed():
    import pathlib
    import subprocess
    import sys
    from importlib.metadata import entry_points

    eps = {ep.name: ep.value for ep in entry_points(group="console_scripts")}
    assert eps.get("flrs-batch") == "flrs_core.batch_cli:main"
    exe = pathlib.Path(sys.executable).parent / "flrs-batch"
    out = subprocess.run([str(exe), "solve", "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "--scheduler" in out.stdout and "--chunk" in out.stdout


def test_method_and_cone_shift_reach_solve_many(tmp_path):
    d, t = _table(40, 4, seed=7)
    code, dst = _solve(tmp_path, t, "--method", "flrs")
    assert code == 0
    ref = solve_many(d.positions, d.normals, d.friction, d.wrenches, method="flrs")
    out = pq.read_table(dst)
    assert out.column("method").to_pylist() == ref.method.tolist() == ["flrs"] * 40
    np.testing.assert_array_equal(np.array(out.column("forces").to_pylist()), ref.forces)
    code, dst = _solve(tmp_path, t, "--cone-shift", "0.05")
    assert code == 0
    ref = solve_many(d.positions, d.normals, d.friction, d.wrenches, cone_shift=0.05)
    np.testing.assert_array_equal(
        np.array(pq.read_table(dst).column("forces").to_pylist()), ref.forces
    )


# ----------------------------------------------------------------------------------
# the contact-model columns (min_normal_force, max_normal_force, torsional_friction)
# ----------------------------------------------------------------------------------
def _model_table(k, m, seed, **columns):
    d = synthetic_grasps(k, m, seed=seed, model=True)
    model = {name: getattr(d, name) for name in MODEL_COLUMNS}
    model.update(columns)
    model = {name: value for name, value in model.items() if value is not None}
    ids = np.arange(k, dtype=np.int64)
    return d, model, table_from_arrays(ids, d.positions, d.normals, d.friction, d.wrenches, **model)


def _looped(d, model, i):
    """``solve(Grasp(..., contact model of row i), Q[i])``: what row i must equal."""
    kw = {name: value[i] for name, value in model.items()}
    return solve(
        Grasp(d.positions[i], d.normals[i], d.friction[i], **kw), d.wrenches[i], method="optimal"
    )


def test_model_columns_are_read_and_checked_per_contact():
    d, model, t = _model_table(30, 4, seed=3)
    c = read_chunk(t.combine_chunks().to_batches()[0], 0)
    assert sorted(c.model) == sorted(MODEL_COLUMNS)
    for name in MODEL_COLUMNS:
        np.testing.assert_array_equal(c.model[name], model[name].reshape(-1))
    assert np.isinf(c.model["max_normal_force"]).any()  # inf (no ceiling) is accepted
    # only one of them present: the others are absent from the chunk (the defaults)
    _, _, t1 = _model_table(10, 4, seed=3, min_normal_force=None, max_normal_force=None)
    c1 = read_chunk(t1.combine_chunks().to_batches()[0], 0)
    assert list(c1.model) == ["torsional_friction"]


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("min_normal_force", -0.5, ["min_normal_force", "-0.5", ">= 0"]),
        ("min_normal_force", float("nan"), ["min_normal_force", "not finite"]),
        ("min_normal_force", float("inf"), ["min_normal_force", "not finite"]),
        ("max_normal_force", float("nan"), ["max_normal_force", "nan"]),
        ("max_normal_force", -1.0, ["max_normal_force", "-1.0"]),
        ("max_normal_force", 0.01, ["min_normal_force", "above max_normal_force"]),
        ("torsional_friction", -0.001, ["torsional_friction", "-0.001"]),
        ("torsional_friction", float("inf"), ["torsional_friction", "not finite"]),
    ],
)
def test_a_bad_model_value_names_row_and_contact_and_nothing_is_written(
    tmp_path, capsys, name, value, words
):
    lo = np.full((300, 4), 0.1)
    d, model, _ = _model_table(300, 4, seed=4, min_normal_force=lo)
    arr = np.array(model[name], dtype=float)
    arr[70, 2] = value  # in the first chunk: refused before anything is solved
    model[name] = arr
    t = table_from_arrays(np.arange(300), d.positions, d.normals, d.friction, d.wrenches, **model)
    code, dst = _solve(tmp_path, t, "--chunk", "100")
    assert code == 2
    err = capsys.readouterr().err
    assert "row 70 (grasp_id 70), contact 2" in err, err
    for w in words:
        assert w in err, (w, err)
    assert not dst.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.parquet"]


def test_a_bad_model_value_in_a_late_chunk_leaves_no_output(tmp_path, capsys):
    d, model, _ = _model_table(300, 4, seed=4)
    model["torsional_friction"][230, 1] = -1.0
    t = table_from_arrays(np.arange(300), d.positions, d.normals, d.friction, d.wrenches, **model)
    code, dst = _solve(tmp_path, t, "--chunk", "100")
    assert code == 2
    err = capsys.readouterr().err
    assert "row 230 (grasp_id 230), contact 1: torsional_friction" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.parquet"]


def test_a_ragged_or_null_model_column_names_the_row(tmp_path, capsys):
    _, _, t = _model_table(40, 4, seed=5)
    values = t.column("torsional_friction").to_pylist()
    values[11] = values[11][:2]
    code, dst = _solve(tmp_path, _with_column(t, "torsional_friction", values))
    assert code == 2
    err = capsys.readouterr().err
    assert "row 11 (grasp_id 11)" in err and "ragged" in err and "torsional_friction" in err
    values = t.column("max_normal_force").to_pylist()
    values[7][3] = None
    code, dst = _solve(tmp_path, _with_column(t, "max_normal_force", values))
    assert code == 2
    err = capsys.readouterr().err
    assert "row 7 (grasp_id 7), contact 3" in err and "null" in err
    assert not dst.exists()


def test_model_columns_give_the_looped_solve_answers_and_torques(tmp_path):
    d, model, t = _model_table(120, 4, seed=6)
    code, dst = _solve(tmp_path, t, "--chunk", "50")
    assert code == 0
    out = pq.read_table(dst)
    assert "torques" in out.column_names
    forces = np.array(out.column("forces").to_pylist())
    torques = np.array(out.column("torques").to_pylist())
    status = out.column("status").to_pylist()
    assert len(set(status)) > 1 or status[0] == "converged"
    soft_rows = 0
    for i in range(120):
        ref = _looped(d, model, i)
        assert status[i] == str(ref.status), i
        np.testing.assert_array_equal(forces[i], ref.forces)
        np.testing.assert_array_equal(torques[i], ref.torques)
        soft_rows += bool(np.any(ref.torques != 0.0))
    assert soft_rows > 10  # the torsional friction did reach the solver
    # bounds alone (no torsional_friction column): no torques column, the bounded answers
    del model["torsional_friction"]
    t2 = table_from_arrays(np.arange(120), d.positions, d.normals, d.friction, d.wrenches, **model)
    code, dst2 = _solve(tmp_path, t2, "--chunk", "50")
    assert code == 0
    out2 = pq.read_table(dst2)
    assert "torques" not in out2.column_names
    f2 = np.array(out2.column("forces").to_pylist())
    for i in range(0, 120, 7):
        np.testing.assert_array_equal(f2[i], _looped(d, model, i).forces)


@pytest.mark.timeout(300)
def test_dask_run_with_model_columns_gives_the_single_process_output(tmp_path):
    pytest.importorskip("dask.distributed")
    src = tmp_path / "g.parquet"
    write_synthetic_parquet(src, 600, 4, seed=8, chunk=200, model=True)
    one, dask = tmp_path / "one.parquet", tmp_path / "dask.parquet"
    assert main(["solve", str(src), str(one), "--chunk", "90", "--quiet"]) == 0
    args = ["solve", str(src), str(dask), "--chunk", "90", "--quiet", "--scheduler", "local"]
    assert main(args) == 0
    a, b = pq.read_table(one), pq.read_table(dask)
    assert "torques" in a.column_names and a.equals(b)


def test_generate_with_model_writes_the_model_columns(tmp_path):
    src = tmp_path / "g.parquet"
    assert main(["generate", str(src), "--grasps", "50", "--model"]) == 0
    t = pq.read_table(src)
    for name in MODEL_COLUMNS:
        assert name in t.column_names
    d = synthetic_grasps(50, 4, seed=0 * 1_000_003, model=True)
    np.testing.assert_array_equal(
        np.array(t.column("torsional_friction").to_pylist()), d.torsional_friction
    )
    # the model columns are drawn after the rest: the geometry does not change with them
    plain = synthetic_grasps(50, 4, seed=0)
    np.testing.assert_array_equal(plain.positions, d.positions)


@pytest.mark.timeout(600)
def test_bench_batch_prints_its_floors():
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_batch.py"), "--quick"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    floors = [line for line in out.stdout.splitlines() if line.startswith("floor ")]
    assert len(floors) == 5, out.stdout
    for key in ("end to end", "Dask local", "identical", "memory bounded", "independent of"):
        assert any(key in line and (": met" in line or ": NOT met" in line) for line in floors)
    assert "identical to the single-process output: met" in out.stdout  # never a NOT here
    assert "| flrs-batch, chunk 5,000 |" in out.stdout


@pytest.mark.parametrize("mixed", [False, True])
def test_blocks_within_a_chunk_change_no_bit(tmp_path, monkeypatch, mixed):
    """solve_chunk cuts a chunk into SOLVE_BLOCK-row solve_many calls (memory bounded by
    the block): the output is the one of a single call per chunk, bit for bit."""
    import flrs_core.batch_cli as bc

    if mixed:
        _, t3 = _table(45, 3, seed=4)
        _, t5 = _table(38, 5, seed=5, first_id=45)
        table = pa.concat_tables([t3, t5])
    else:
        table = _table(83, 4, seed=6)[1]
    src = tmp_path / "in.parquet"
    pq.write_table(table, src)
    whole, blocked = tmp_path / "whole.parquet", tmp_path / "blocked.parquet"
    assert main(["solve", str(src), str(whole), "--chunk", "100", "--quiet"]) == 0
    calls = []
    real = bc.solve_chunk.__globals__["_result_columns"]

    def counting(r, soft, capacity=False):
        calls.append(r.forces.shape[0])
        return real(r, soft, capacity)

    monkeypatch.setattr(bc, "SOLVE_BLOCK", 10)
    monkeypatch.setattr(bc, "_result_columns", counting)
    assert main(["solve", str(src), str(blocked), "--chunk", "100", "--quiet"]) == 0
    assert max(calls) == 10 and sum(calls) == table.num_rows and len(calls) >= 9
    assert pq.read_table(blocked).equals(pq.read_table(whole))


def _worker_settings():
    import os

    import dask

    return (
        os.environ.get("MALLOC_TRIM_THRESHOLD_"),
        os.environ.get("OMP_NUM_THREADS"),
        dask.config.get("distributed.worker.profile.enabled"),
        dask.config.get("distributed.admin.tick.interval"),
    )


def test_local_cluster_workers_get_no_malloc_trim_and_no_profiler():
    """The LocalCluster flrs-batch starts: the Nanny adds no MALLOC_TRIM_THRESHOLD_ to the
    workers' environment (it cost 6-17 % CPU per chunk), keeps one BLAS thread, and the
    workers' profiler is off (design.md, flrs-batch on Dask); it starts while port 8787,
    Dask's default for the scheduler's HTTP server, is taken."""
    pytest.importorskip("dask.distributed")
    import os
    import socket

    from flrs_core.batch_cli import _client

    before = os.environ.get("MALLOC_TRIM_THRESHOLD_")
    # Dask's default HTTP port taken (by another cluster on the machine): no conflict
    held = socket.socket()
    try:
        held.bind(("127.0.0.1", 8787))
        held.listen()
    except OSError:
        pass  # (taken already)
    try:
        client, cluster = _client("local", 1)
        try:
            (settings,) = client.run(_worker_settings).values()
        finally:
            client.close()
            cluster.close()
    finally:
        held.close()
    assert settings == (before, "1", False, "500ms")


def test_quantile_sketch_is_within_its_resolution_of_numpy_and_bounded():
    rng = np.random.default_rng(11)
    values = np.exp(rng.normal(0.0, 2.0, 20_000))
    values[:5] = 0.0
    sketch = QuantileSketch()
    for part in np.array_split(values, 9):
        sketch.add(part)
    qs = (0.0, 0.05, 0.5, 0.95, 1.0)
    got, want = np.array(sketch.quantiles(qs)), np.quantile(values, qs)
    assert sketch.count == values.size
    np.testing.assert_allclose(got, want, rtol=2.0**-SKETCH_BITS, atol=0.0)
    # chunks in another order: the same buckets, the same quantiles
    other = QuantileSketch()
    for part in np.array_split(rng.permutation(values), 4):
        other.add(part)
    np.testing.assert_array_equal(other.keys, sketch.keys)
    np.testing.assert_array_equal(other.counts, sketch.counts)
    assert other.quantiles(qs) == sketch.quantiles(qs)
    # memory: a million values in one power of two use at most 2**SKETCH_BITS buckets
    one = QuantileSketch()
    for _ in range(10):
        one.add(1.0 + rng.random(100_000))
    assert one.count == 1_000_000 and len(one.keys) <= 2**SKETCH_BITS
    # NaN left out, inf kept, negative refused, nothing counted: NaN
    s = QuantileSketch()
    s.add([1.0, np.inf, np.inf, np.nan])
    assert s.count == 3 and s.quantiles((0.5, 1.0)) == [np.inf, np.inf]
    assert abs(s.quantiles((0.0,))[0] - 1.0) <= 2.0**-SKETCH_BITS
    s.add([-np.inf])  # (a capacity: no multiple of the wrench can be held)
    assert s.count == 4 and s.quantiles((0.0, 1.0)) == [-np.inf, np.inf]
    with pytest.raises(ValueError, match=">= 0"):
        s.add([-1.0])
    assert np.isnan(QuantileSketch().quantiles((0.5,))).all()


def test_summary_quantiles_match_the_output_file(tmp_path):
    src, dst = tmp_path / "g.parquet", tmp_path / "r.parquet"
    write_synthetic_parquet(src, 600, 4, seed=8)
    summary = run_solve(src, dst, chunk=97, progress=False, stream=io.StringIO())
    out = pq.read_table(dst)
    norms = out.column("force_norm").to_numpy()[out.column("converged").to_numpy()]
    want = np.quantile(norms, [0.05, 0.5, 0.95])
    np.testing.assert_allclose(summary["norm_quantiles"], want, rtol=2.0**-SKETCH_BITS)
    assert "capacity" not in out.column_names and "capacity_quantiles" not in summary


def test_capacity_column_equals_solve_many_and_is_summarized(tmp_path, capsys):
    k, m = 60, 4
    ceilings = np.random.default_rng(9).uniform(5.0, 40.0, (k, m))  # every contact: finite
    d, model, table = _model_table(k, m, seed=9, max_normal_force=ceilings)
    model.pop("torsional_friction")
    table = table.drop(["torsional_friction"])
    code, dst = _solve(tmp_path, table, "--capacity", "--chunk", "25")
    assert code == 0
    text = capsys.readouterr().out
    out = pq.read_table(dst)
    ref = solve_many(d.positions, d.normals, d.friction, d.wrenches, capacity=True, **model)
    np.testing.assert_array_equal(out.column("capacity").to_numpy(), ref.capacity)
    # ceilings on every contact: finite capacities, or -inf where a minimum grip cannot
    # be balanced (the sketch counts those too)
    assert not np.isnan(ref.capacity).any() and (ref.capacity == -np.inf).any()
    assert not (ref.capacity == np.inf).any()
    median = np.quantile(ref.capacity, 0.5)
    assert np.isfinite(median)
    line = next(x for x in text.splitlines() if x.startswith("capacity"))
    assert (
        f"median {median:.4g}" in line
        or abs(float(line.split("median ")[1].split(",")[0]) - median) <= 2.0**-SKETCH_BITS * median
    )

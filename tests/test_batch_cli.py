"""flrs-batch: Parquet in and out, chunk by chunk, the same answers as solve_many in memory,
and bad datasets refused with the row named and nothing written."""

from __future__ import annotations

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

from flrs_core import solve_many  # noqa: E402
from flrs_core.batch_cli import main, read_chunk, table_from_arrays  # noqa: E402
from flrs_core.datasets import synthetic_grasps  # noqa: E402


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
    ids, m, P, N, mu, s, Q = read_chunk(table.combine_chunks().to_batches()[0], 0)
    ref = solve_many(P.reshape(-1, 4, 3), N.reshape(-1, 4, 3), mu.reshape(-1, 4), Q)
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

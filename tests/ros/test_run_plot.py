"""The load generator's PNG: drawn beside the CSV when matplotlib is there, and said so."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import WAIT_S
from test_load_generator import _generator, _run

from flrs_ros import run_plot

pytestmark = pytest.mark.timeout(3 * WAIT_S)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _png_shape(path):
    from matplotlib.image import imread

    return imread(path).shape


def test_write_run_png_draws_answered_and_unanswered(tmp_path):
    pytest.importorskip("matplotlib")
    n = 50
    forces = [None if i % 7 == 0 else np.full((3, 3), 0.1 * i) for i in range(n)]
    path = run_plot.write_run_png(
        tmp_path / "sub" / "run.png",
        sent_s=np.arange(n) * 0.01,
        latency_ms=[np.nan if f is None else 1.0 + 0.01 * i for i, f in enumerate(forces)],
        status=[-1 if f is None else 1 for f in forces],
        forces=forces,
        status_names={1: "converged"},
        title="synthetic",
    )
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert _png_shape(path)[:2] == (900, 900)
    # No answers at all still gives a picture (a run against a mute solver).
    empty = run_plot.write_run_png(
        tmp_path / "empty.png",
        sent_s=[0.0, 0.1],
        latency_ms=[np.nan, np.nan],
        status=[-1, -1],
        forces=[None, None],
        status_names={},
    )
    assert empty.read_bytes()[:8] == PNG_MAGIC


def test_run_writes_png_beside_csv_and_says_where(ros_context, solver, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    s = solver(answer_every_command=True, command_timeout=0.0)
    gen = _generator(ros_context, tmp_path, rate=200.0)
    _run(ros_context, [s, gen], gen)
    png = tmp_path / "out.png"
    assert png.read_bytes()[:8] == PNG_MAGIC
    out = capsys.readouterr().out
    (line,) = [x for x in out.splitlines() if x.startswith("png ")]
    assert line.split()[-1] == str(png)


def test_no_png_without_matplotlib_or_when_not_asked(
    ros_context, solver, tmp_path, capsys, monkeypatch
):
    s = solver(answer_every_command=True, command_timeout=0.0)
    gen = _generator(ros_context, tmp_path, rate=200.0, plot=False, output=str(tmp_path / "a.csv"))
    _run(ros_context, [s, gen], gen)
    assert not (tmp_path / "a.png").exists() and (tmp_path / "a.csv").exists()
    assert not [x for x in capsys.readouterr().out.splitlines() if x.startswith("png ")]

    # As if matplotlib were not installed: the run and its CSV go on, the summary says why.
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    gen = _generator(ros_context, tmp_path, rate=200.0, output=str(tmp_path / "b.csv"))
    _run(ros_context, [s, gen], gen)
    assert gen.exit_code == 0 and (tmp_path / "b.csv").exists()
    assert not (tmp_path / "b.png").exists()
    (line,) = [x for x in capsys.readouterr().out.splitlines() if x.startswith("png ")]
    assert "matplotlib is not installed" in line

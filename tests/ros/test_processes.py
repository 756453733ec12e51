"""The two console scripts as separate processes, discovery on loopback only.

Runs ``<venv>/bin/solver_node`` and ``<venv>/bin/load_generator_node`` (found next to
``sys.executable``, or in ``<prefix>/lib/flrs_ros`` where setup.cfg installs them); when
they are not installed, ``python -m flrs_ros.<module>`` from this checkout stands in.
Children are stopped by their own PID only: SIGINT, then SIGTERM, never SIGKILL unless
they hang (which fails the test).
"""

from __future__ import annotations

import csv
import signal
import subprocess
import time

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]

from procs import ChildProcess, fastdds_shm, leaked_shm, node_command, ros_args  # noqa: E402



@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM],
                         ids=["sigint", "sigterm"])
def test_solver_and_load_generator_processes(tmp_path, child_env, stop_signal):
    shm_before = fastdds_shm()
    solver_cmd = node_command("solver_node", "flrs_ros.solver_node")
    load_cmd = node_command("load_generator_node", "flrs_ros.load_generator_node")
    solver = ChildProcess(ros_args(solver_cmd, ["answer_every_command:=true",
                                                "command_timeout:=0.0"]),
                          child_env, tmp_path / "solver.log")
    load = None
    try:
        assert solver.wait_for("ready", 60.0), solver.text()
        out = tmp_path / "answers.csv"
        load = ChildProcess(ros_args(load_cmd, [f"output:={out}", "rate:=100.0",
                                                "discovery_timeout:=30.0"]),
                            child_env, tmp_path / "load.log")
        deadline = time.monotonic() + 90.0
        while load.proc.poll() is None and time.monotonic() < deadline:
            load.note_shm()  # the segments each child maps (the leak check below)
            solver.note_shm()
            time.sleep(0.1)
        code_load = load.stop(signal.SIGINT)  # (already exited, unless it hung)
        summary = load.text()
        assert code_load == 0, summary
        for line in ("sent          72", "answered      72", "unanswered    0"):
            assert line in summary, summary
        assert str(out) in summary
        with open(out, newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == 72
        assert all(r["outcome"] == "answered" and r["converged"] == "1" for r in rows)
        assert all(float(r["latency_s"]) > 0 for r in rows)
    finally:
        code = solver.stop(stop_signal)
        if load is not None:
            load.close()
    log = solver.text()
    assert code == 0, log
    assert "Traceback" not in log, log
    # What the two children mapped and nobody maps any more.  Only theirs: other Fast DDS
    # users on this machine (and files leaked before the test) are not this test's.
    mapped = solver.seen_shm | (load.seen_shm if load is not None else set())
    assert mapped, "the children mapped no Fast DDS segment: the check would prove nothing"
    leaked = set(leaked_shm(mapped)) - shm_before
    assert not leaked, f"shared-memory files left behind: {sorted(leaked)}"


def test_load_generator_without_solver_fails_clearly(tmp_path, child_env):
    load_cmd = node_command("load_generator_node", "flrs_ros.load_generator_node")
    load = subprocess.run(ros_args(load_cmd, ["discovery_timeout:=1.0",
                                              f"output:={tmp_path / 'none.csv'}"]),
                          env=child_env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=60)
    assert load.returncode == 2
    assert "no solver found" in load.stdout + load.stderr


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM],
                         ids=["sigint", "sigterm"])
def test_interrupted_load_generator_still_summarizes(tmp_path, child_env, stop_signal):
    """Stopped mid-run, the load generator writes what it recorded and exits 0."""
    solver = ChildProcess(ros_args(node_command("solver_node", "flrs_ros.solver_node"),
                                   ["answer_every_command:=true"]),
                          child_env, tmp_path / "solver.log")
    try:
        assert solver.wait_for("ready", 60.0), solver.text()
        out = tmp_path / "answers.csv"
        load = ChildProcess(ros_args(node_command("load_generator_node",
                                                  "flrs_ros.load_generator_node"),
                                     [f"output:={out}", "rate:=100.0", "duration:=60.0",
                                      "discovery_timeout:=30.0"]),
                            child_env, tmp_path / "load.log")
        try:
            assert load.wait_for("solver found", 45.0), load.text()
            time.sleep(2.0)  # about 200 commands at 100 Hz, a minute before its end
            code = load.stop(stop_signal)
        finally:
            load.close()
    finally:
        solver.stop(signal.SIGINT)
        solver.close()
    text = load.text()
    assert code == 0, text
    assert "Traceback" not in text, text
    assert "answered" in text and str(out) in text, text
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and all(float(r["latency_s"]) > 0 for r in rows if r["outcome"] == "answered")
    assert sum(r["outcome"] == "answered" for r in rows) >= 50, len(rows)  # ~200 sent

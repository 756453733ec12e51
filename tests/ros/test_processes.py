"""The two console scripts as separate processes, discovery on loopback only.

Runs ``<venv>/bin/solver_node`` and ``<venv>/bin/load_generator_node`` (found next to
``sys.executable``, or in ``<prefix>/lib/flrs_ros`` where setup.cfg installs them); when
they are not installed, ``python -m flrs_ros.<module>`` from this checkout stands in.
Children are stopped by their own PID only: SIGINT, then SIGTERM, never SIGKILL unless
they hang (which fails the test).  Waits are for conditions (a log line, an exit, answers
seen by a probe in this process) with deadlines sized for a busy machine (procs.START_S,
procs.STOP_S, conftest.WAIT_S); each test's timeout is above the sum of its deadlines.
"""

from __future__ import annotations

import csv
import signal
import subprocess
import time

import pytest

from conftest import WAIT_S  # noqa: E402
from procs import (START_S, STOP_S, ChildProcess, LoopbackProbe, fastdds_shm,  # noqa: E402
                   leaked_shm, node_command, ros_args)

#: The solver's start, the generator's start and discovery, its run, two stops.
pytestmark = [pytest.mark.slow, pytest.mark.timeout(2 * START_S + WAIT_S + 2 * STOP_S + 60)]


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
        assert solver.wait_for("ready", START_S), solver.text()
        out = tmp_path / "answers.csv"
        load = ChildProcess(ros_args(load_cmd, [f"output:={out}", "rate:=100.0",
                                                f"discovery_timeout:={START_S}"]),
                            child_env, tmp_path / "load.log")
        # Until it exits by itself: start, discovery, 72 commands and their answers.
        deadline = time.monotonic() + START_S + WAIT_S
        while load.proc.poll() is None and time.monotonic() < deadline:
            load.note_shm()  # the segments each child maps (the leak check below)
            solver.note_shm()
            time.sleep(0.1)  # polling the children's /proc entries and exit status
        code_load = load.stop(signal.SIGINT, timeout=STOP_S)  # (already exited, unless it hung)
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
        code = solver.stop(stop_signal, timeout=STOP_S)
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
                          timeout=START_S)
    assert load.returncode == 2
    assert "no solver found" in load.stdout + load.stderr


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM],
                         ids=["sigint", "sigterm"])
def test_interrupted_load_generator_still_summarizes(tmp_path, child_env, monkeypatch,
                                                     stop_signal):
    """Stopped mid-run, the load generator writes what it recorded and exits 0."""
    probe = LoopbackProbe(child_env, monkeypatch, commands=False)  # sees the answers
    solver = ChildProcess(ros_args(node_command("solver_node", "flrs_ros.solver_node"),
                                   ["answer_every_command:=true"]),
                          child_env, tmp_path / "solver.log")
    try:
        assert probe.wait_for_log(solver, "ready", START_S), solver.text()
        out = tmp_path / "answers.csv"
        load = ChildProcess(ros_args(node_command("load_generator_node",
                                                  "flrs_ros.load_generator_node"),
                                     [f"output:={out}", "rate:=100.0", "duration:=600.0",
                                      f"discovery_timeout:={START_S}"]),
                            child_env, tmp_path / "load.log")
        try:
            assert probe.wait_for_log(load, "solver found", START_S), load.text()
            # Mid-run: answers are flowing, and the run has most of its 600 s to go.
            assert probe.spin_until(lambda: len(probe.answered) >= 50, WAIT_S), load.text()
            assert load.proc.poll() is None, load.text()
            code = load.stop(stop_signal, timeout=STOP_S)
        finally:
            load.close()
    finally:
        solver.stop(signal.SIGINT, timeout=STOP_S)
        solver.close()
        probe.close()
    text = load.text()
    assert code == 0, text
    assert "Traceback" not in text, text
    assert "answered" in text and str(out) in text, text
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    sent = int(next(line.split()[1] for line in text.splitlines() if line.startswith("sent")))
    assert len(rows) == sent  # every command it sent is in the CSV
    answered = [r for r in rows if r["outcome"] == "answered"]
    assert answered and all(float(r["latency_s"]) > 0 for r in answered), len(rows)

"""Start-up of solver_node as a process: it says whether it compiles or loads its
kernels, and a stop signal while it compiles ends it at once with exit code 0.

A cold start compiles for a minute or more; these tests stop it early, so they are cheap.
They assert what happened (exit code, messages), not how fast: the measured stop time is
printed (``-s``) and quoted in the README.
"""

from __future__ import annotations

import signal
import time

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

from procs import ChildProcess, node_command, ros_args  # noqa: E402


def _solver(env, log):
    return ChildProcess(ros_args(node_command("solver_node", "flrs_ros.solver_node"), []), env, log)


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_a_stop_while_compiling_ends_the_solver_at_once(tmp_path, child_env, stop_signal):
    env = dict(child_env, FLRS_CACHE_DIR=str(tmp_path / "empty-cache"))
    solver = _solver(env, tmp_path / "solver.log")
    try:
        assert solver.wait_for("compiling the numba kernels", 120.0), solver.text()
        time.sleep(1.0)  # inside the compile, not before it
        assert solver.proc.poll() is None, solver.text()
        t0 = time.monotonic()
        code = solver.stop(stop_signal, timeout=60.0)
        print(f"\nstopped {time.monotonic() - t0:.2f} s after {stop_signal.name} while compiling")
    finally:
        solver.close()
    log = solver.text()
    assert code == 0, log
    assert "Traceback" not in log, log
    assert "stopped while the kernels were being prepared" in log, log
    assert "ready:" not in log, log


def test_a_warm_start_says_it_loads_and_when_it_is_ready(tmp_path, child_env):
    import flrs_core

    flrs_core.warmup()  # this session's cache is the children's: fill it if it is not
    solver = _solver(child_env, tmp_path / "solver.log")
    try:
        assert solver.wait_for("ready:", 120.0), solver.text()
        code = solver.stop(signal.SIGINT)
    finally:
        solver.close()
    log = solver.text()
    assert code == 0, log
    assert "loading the compiled numba kernels from" in log, log
    assert "kernels ready in" in log and "(0 compiled," in log, log
    assert log.index("kernels ready in") < log.index("ready:"), log


def test_the_load_generator_says_it_waits_and_why_it_gives_up(tmp_path, child_env):
    import subprocess

    load_cmd = node_command("load_generator_node", "flrs_ros.load_generator_node")
    out = subprocess.run(
        ros_args(load_cmd, ["discovery_timeout:=6.0", f"output:={tmp_path / 'none.csv'}"]),
        env=child_env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    text = out.stdout + out.stderr
    assert out.returncode == 2, text
    assert "still waiting for the solver (5 s of up to 6 s" in text, text
    assert "giving up: no solver found within 6 s (parameter discovery_timeout)" in text, text

"""The two console scripts as separate processes, discovery on loopback only.

Runs ``<venv>/bin/solver_node`` and ``<venv>/bin/load_generator_node`` (found next to
``sys.executable``, or in ``<prefix>/lib/flrs_ros`` where setup.cfg installs them); when
they are not installed, ``python -m flrs_ros.<module>`` from this checkout stands in.
Children are stopped by their own PID only: SIGINT, then SIGTERM, never SIGKILL unless
they hang (which fails the test).
"""

from __future__ import annotations

import csv
import importlib.util
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]

REPO = Path(__file__).resolve().parents[2]


def _command(script: str, module: str) -> list:
    for folder in (Path(sys.executable).parent, Path(sys.prefix) / "lib" / "flrs_ros"):
        exe = folder / script
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    if importlib.util.find_spec("flrs_ros") is None:
        pytest.skip(f"{script} is not installed and flrs_ros is not importable")
    return [sys.executable, "-m", module]


@pytest.fixture
def child_env(tmp_path):
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(random.randint(1, 100))
    env.setdefault("ROS_LOG_DIR", str(tmp_path / "ros-logs"))
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in
                                        env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _shm() -> set:
    try:
        return {p.name for p in Path("/dev/shm").iterdir() if "fastdds" in p.name}
    except OSError:
        return set()


def _mapped_somewhere(name: str) -> bool:
    """Is /dev/shm/<name> still mapped or open by any process (i.e. not leaked)?"""
    target = f"/dev/shm/{name}"
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if target in (proc / "maps").read_text():
                return True
        except OSError:
            continue
    return False


class Child:
    def __init__(self, cmd, env, log: Path):
        self.log = log
        self._fh = open(log, "w")
        self.proc = subprocess.Popen(cmd, env=env, stdout=self._fh, stderr=subprocess.STDOUT,
                                     cwd=log.parent)

    def text(self) -> str:
        return self.log.read_text()

    def wait_for(self, needle: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if needle in self.text():
                return True
            if self.proc.poll() is not None:
                return needle in self.text()
            time.sleep(0.05)  # polling a log file of another process
        return False

    def stop(self, sig, timeout: float = 15.0):
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            self.close()

    def close(self):
        if self.proc.poll() is None:  # a hung child: SIGTERM, then SIGKILL by its PID
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._fh.close()


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM],
                         ids=["sigint", "sigterm"])
def test_solver_and_load_generator_processes(tmp_path, child_env, stop_signal):
    shm_before = _shm()
    solver_cmd = _command("solver_node", "flrs_ros.solver_node")
    load_cmd = _command("load_generator_node", "flrs_ros.load_generator_node")
    solver = Child(solver_cmd + ["--ros-args", "-p", "answer_every_command:=true",
                                 "-p", "command_timeout:=0.0"], child_env,
                   tmp_path / "solver.log")
    try:
        assert solver.wait_for("ready", 60.0), solver.text()
        out = tmp_path / "answers.csv"
        load = subprocess.run(
            load_cmd + ["--ros-args", "-p", f"output:={out}", "-p", "rate:=100.0",
                        "-p", "discovery_timeout:=30.0"],
            env=child_env, cwd=tmp_path, capture_output=True, text=True, timeout=90)
        assert load.returncode == 0, load.stdout + load.stderr
        summary = load.stdout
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
    log = solver.text()
    assert code == 0, log
    assert "Traceback" not in log, log
    leaked = {n for n in _shm() - shm_before if not _mapped_somewhere(n)}
    assert not leaked, f"shared-memory files left behind: {sorted(leaked)}"


def test_load_generator_without_solver_fails_clearly(tmp_path, child_env):
    load_cmd = _command("load_generator_node", "flrs_ros.load_generator_node")
    load = subprocess.run(load_cmd + ["--ros-args", "-p", "discovery_timeout:=1.0",
                                      "-p", f"output:={tmp_path / 'none.csv'}"],
                          env=child_env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=60)
    assert load.returncode == 2
    assert "no solver found" in load.stdout + load.stderr

"""Helpers for the tests that run the nodes as separate processes (loopback only).

Children are stopped by their own PID (SIGINT or SIGTERM, then SIGTERM/SIGKILL if hung);
shared-memory checks tell a Fast DDS segment a process leaked from one still in use.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


def node_command(script: str, module: str) -> list:
    """The installed console script, or ``python -m module`` when it is not installed."""
    for folder in (Path(sys.executable).parent, Path(sys.prefix) / "lib" / "flrs_ros"):
        exe = folder / script
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    if importlib.util.find_spec("flrs_ros") is None:
        pytest.skip(f"{script} is not installed and flrs_ros is not importable")
    return [sys.executable, "-m", module]


def fastdds_shm() -> set:
    """Names of the Fast DDS files in /dev/shm now."""
    try:
        return {p.name for p in Path("/dev/shm").iterdir() if "fastdds" in p.name}
    except OSError:
        return set()


def shm_in_use(name: str) -> bool:
    """Is /dev/shm/<name> still mapped by any process (i.e. not leaked)?"""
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


def own_shm(pid: int) -> set:
    """/dev/shm/fastdds_* files a running process has mapped or open."""
    names = set()
    try:
        for line in Path(f"/proc/{pid}/maps").read_text().splitlines():
            path = line.split()[-1] if line.split() else ""
            if path.startswith("/dev/shm/fastdds_"):
                names.add(Path(path).name)
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("/dev/shm/fastdds_"):
                names.add(Path(target).name)
    except OSError:
        pass
    return names


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


class ChildProcess:
    """A child process with its output in a log file; stopped by its own PID."""

    def __init__(self, cmd, env, log: Path):
        self.log = log
        self._fh = open(log, "w")
        self.proc = subprocess.Popen(cmd, env=env, stdout=self._fh, stderr=subprocess.STDOUT,
                                     cwd=log.parent)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def text(self) -> str:
        return self.log.read_text()

    def wait_for(self, needle: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if needle in self.text():
                return True
            if self.proc.poll() is not None:
                return needle in self.text()
            time.sleep(0.05)  # polling another process's log
        return False

    def stop(self, sig=signal.SIGINT, timeout: float = 15.0):
        """Send ``sig`` and return the exit code, or None if it hung (then terminated)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None
        finally:
            self.close()

    def close(self):
        if self.proc.poll() is None:  # a hung child: SIGTERM, then SIGKILL, by its PID
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if not self._fh.closed:
            self._fh.close()

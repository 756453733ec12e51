"""Running the nodes as child processes, for the node benchmarks, soaks and tests.

Loopback-only DDS, the child environment, the node command line, a child process with
its output in a log file (stopped by its own PID only), and the Fast DDS shared-memory
checks that tell a leaked segment from one still in use.  Plain Python, no pytest, no
rclpy: tests/ros/procs.py imports it beside itself, and the node benchmarks and the soak
(``benchmarks/bench_nodes.py``, ``soak_nodes.py``, ...) put this folder on ``sys.path``.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from flrs_ros.spin import DEADLINE_EXIT  # (plain Python: rclpy is imported in its functions)

REPO = Path(__file__).resolve().parents[2]
SHM_PREFIX = "fastdds_"
#: Logs of the children that stopped at the stop deadline (their log says
#: :data:`flrs_ros.spin.DEADLINE_EXIT`; tests/ros/conftest.py lists them at the end of the
#: session: a stop that took rclpy's lost wake-up path).
DEADLINE_STOPS: list = []


def keep_dds_on_loopback(log_prefix: str) -> None:
    """Set before rclpy is imported: loopback discovery, a random domain, logs in /tmp."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(1, 100)))
    os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix=log_prefix))


def child_env() -> dict:
    """This process's environment with the checkout on PYTHONPATH and unbuffered output."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    )
    env["PYTHONUNBUFFERED"] = "1"
    return env


def installed_script(script: str) -> str | None:
    """The path of an installed console script: next to the interpreter, or in
    ``<prefix>/lib/flrs_ros`` where setup.cfg puts them for ``ros2 run``; else None."""
    for folder in (Path(sys.executable).parent, Path(sys.prefix) / "lib" / "flrs_ros"):
        exe = folder / script
        if exe.is_file() and os.access(exe, os.X_OK):
            return str(exe)
    return None


def node_command(script: str, module: str) -> list:
    """The installed console script, or ``python -m module`` when it is not installed."""
    exe = installed_script(script)
    return [exe] if exe is not None else [sys.executable, "-m", module]


def ros_args(command: list, params=()) -> list:
    """``command --ros-args -p p1 -p p2 ...`` for parameters written ``name:=value``."""
    out = list(command) + ["--ros-args"]
    for p in params:
        out += ["-p", p]
    return out


# --------------------------------------------------------------------------------------
# Fast DDS shared memory
# --------------------------------------------------------------------------------------


def fastdds_shm() -> set:
    """Names of the Fast DDS files in /dev/shm now."""
    try:
        return {p.name for p in Path("/dev/shm").iterdir() if SHM_PREFIX in p.name}
    except OSError:
        return set()


def shm_in_use(name: str) -> bool:
    """Is /dev/shm/<name> still mapped or held open by any process (i.e. not leaked)?

    Fast DDS maps its segments but only holds its ``*_el`` lock files open, so both the
    memory maps and the open files of every process are looked at.
    """
    target = f"/dev/shm/{name}"
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if target in (proc / "maps").read_text():
                return True
            for fd in (proc / "fd").iterdir():
                try:
                    if os.readlink(fd) == target:
                        return True
                except OSError:
                    continue
        except OSError:
            continue
    return False


def own_shm(pid: int) -> set:
    """/dev/shm/fastdds_* files a running process has mapped or open."""
    names = set()
    try:
        for line in Path(f"/proc/{pid}/maps").read_text().splitlines():
            parts = line.split()
            if parts and parts[-1].startswith("/dev/shm/" + SHM_PREFIX):
                names.add(Path(parts[-1]).name)
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("/dev/shm/" + SHM_PREFIX):
                names.add(Path(target).name)
    except OSError:
        pass
    return names


def leaked_shm(names, settle: float = 2.0) -> list:
    """Those of ``names`` that still exist in /dev/shm with no process mapping or holding
    them, after up to ``settle`` seconds for whoever is still cleaning up."""
    deadline = time.monotonic() + settle
    while True:
        left = sorted(n for n in names if (Path("/dev/shm") / n).exists() and not shm_in_use(n))
        if not left or time.monotonic() >= deadline:
            return left
        time.sleep(0.2)


# --------------------------------------------------------------------------------------
# /proc figures
# --------------------------------------------------------------------------------------


def memory_mb(pid: int) -> dict:
    """``{"VmRSS": MB, "RssAnon": MB}`` of a running process."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "RssAnon"):
            out[key] = int(rest.split()[0]) / 1024.0
    return out


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (all its threads) [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# --------------------------------------------------------------------------------------
# A child process
# --------------------------------------------------------------------------------------


class ChildProcess:
    """A child process with its output in a log file; stopped by its own PID only.

    ``stop(sig)`` sends ``sig`` and waits; a child that does not exit is stopped (SIGABRT,
    which makes faulthandler log its threads' stacks, then SIGKILL, by its PID) and
    ``stop`` returns None: a hang is a failure, with the stacks in the log.
    ``seen_shm`` gathers the Fast DDS segments the child had mapped (noted before stop).
    """

    def __init__(self, cmd, env, log: Path, *, cwd=None):
        self.log = Path(log)
        self._fh = open(self.log, "w")
        self.proc = subprocess.Popen(
            cmd,
            env=env,
            stdout=self._fh,
            stderr=subprocess.STDOUT,
            cwd=self.log.parent if cwd is None else cwd,
        )
        self.seen_shm = set()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def text(self) -> str:
        return self.log.read_text()

    def wait_for(self, needle: str, timeout: float) -> bool:
        """True once ``needle`` is in the log; False on timeout or if the child exited."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if needle in self.text():
                return True
            if self.proc.poll() is not None:
                return needle in self.text()
            time.sleep(0.05)  # polling another process's log
        return False

    def note_shm(self) -> set:
        """Add the segments the child has mapped now to ``seen_shm``; return them."""
        if self.proc.poll() is None:
            self.seen_shm |= own_shm(self.proc.pid)
        return self.seen_shm

    def stop(self, sig=signal.SIGINT, timeout: float = 15.0):
        """Send ``sig`` and return the exit code, or None if it hung (then terminated)."""
        self.note_shm()
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None
        finally:
            self.close()
            if DEADLINE_EXIT in self.text():
                DEADLINE_STOPS.append(str(self.log))

    def close(self) -> None:
        if self.proc.poll() is None:
            # A hung child, by its PID: its native stacks first (gdb, when the machine
            # has it: rclpy's and Fast DDS's threads are not Python's), then SIGABRT, so
            # that faulthandler (on in child_env) writes every thread's Python stack into
            # the log; then SIGKILL.
            self._native_stacks()
            self.proc.send_signal(signal.SIGABRT)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if not self._fh.closed:
            self._fh.close()

    def _native_stacks(self) -> None:
        """Append every thread's native stack (``gdb -batch``, at most 60 s) to the log."""
        gdb = shutil.which("gdb")
        if gdb is None or self._fh.closed:
            return
        cmd = [gdb, "-p", str(self.proc.pid), "-batch", "-ex", "thread apply all bt 30"]
        try:
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
            text = out.stdout + out.stderr
        except (OSError, subprocess.TimeoutExpired) as exc:
            text = f"gdb failed: {exc!r}"
        self._fh.write(f"\n--- native stacks of the hung pid {self.proc.pid} (gdb) ---\n{text}\n")
        self._fh.flush()

"""Helpers for the tests that run the nodes as separate processes (loopback only).

One implementation serves the tests, the node benchmarks and the soak: ``node_procs.py``
beside this file (child processes stopped by their own PID, Fast DDS shared-memory
checks; no pytest, so that the benchmarks import it too).  This module adds what only
tests need: skip when the nodes can be neither run as installed scripts nor imported,
the deadlines of process tests, and a probe that watches the children's topics from the
test process.
"""

from __future__ import annotations

import bisect
import importlib.util
import sys
import time

import pytest

# Re-exported for the test modules (``from procs import ros_args, ...``).
from node_procs import (  # noqa: F401
    ChildProcess,
    fastdds_shm,
    installed_script,
    leaked_shm,
    memory_mb,
    own_shm,
    ros_args,
    shm_in_use,
)

#: Deadline [s] for a node process to start and say "ready" (or for the load generator
#: to find its solver): a Python start with rclpy, the numba cache and DDS discovery,
#: a few seconds on a quiet machine.  Sized for a busy one: it is there for hangs.
START_S = 90.0
#: Deadline [s] for a child to exit after SIGINT/SIGTERM (ChildProcess.stop).
STOP_S = 30.0


def assert_no_shm_left(mapped, before, who="the children") -> None:
    """Of the Fast DDS files ``mapped`` (noted while the children ran), none is left with
    no process mapping or holding it, but those in ``before`` (not the test's: other
    users on this machine, or files leaked before it)."""
    assert mapped, f"{who} mapped no Fast DDS segment: the check would prove nothing"
    left = sorted(set(leaked_shm(mapped)) - before)
    assert not left, f"shared-memory files left behind by {who}: {left}"


#: What ``flrs_ros.node_base._teardown`` prints when a step of a node's teardown fails.
TEARDOWN_FAILURES = ("destroying the node failed", "shutting rclpy down failed")


def node_command(script: str, module: str) -> list:
    """The installed console script, or ``python -m module``; skip if neither can run."""
    exe = installed_script(script)
    if exe is not None:
        return [exe]
    if importlib.util.find_spec("flrs_ros") is None:
        pytest.skip(f"{script} is not installed and flrs_ros is not importable")
    return [sys.executable, "-m", module]


class LoopbackProbe:
    """An rclpy node in the test process that sees the children's ``wrench`` commands and
    ``contact_forces`` answers (loopback discovery, the children's domain).

    It lets a test wait for what happened ("300 commands answered") instead of for how
    long something usually takes.  ``commands`` holds the stamps [ns] of the commands
    seen, ``answered`` the stamps of the commands answered (each once), both sorted.
    The environment is set with ``monkeypatch`` before the context is initialized.
    """

    def __init__(self, env: dict, monkeypatch, *, commands: bool = True):
        import rclpy
        from flrs_interfaces.msg import ContactForces
        from geometry_msgs.msg import WrenchStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from flrs_ros import qos

        for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID"):
            monkeypatch.setenv(key, env[key])
        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("loopback_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.commands = []
        self.answered = []
        self._seen = set()
        deep = qos.reliable(5000)
        if commands:
            self.node.create_subscription(WrenchStamped, "wrench", self._on_command, deep)
        self.node.create_subscription(ContactForces, "contact_forces", self._on_answer, deep)

    def _on_command(self, msg) -> None:
        st = msg.header.stamp
        bisect.insort(self.commands, st.sec * 1_000_000_000 + st.nanosec)

    def _on_answer(self, msg) -> None:
        st = msg.command_stamp
        ns = st.sec * 1_000_000_000 + st.nanosec
        if ns and ns not in self._seen:  # 0: NO_COMMAND; the stream repeats answers
            self._seen.add(ns)
            bisect.insort(self.answered, ns)

    def commands_after(self, ns: int) -> int:
        """How many commands stamped after ``ns`` were seen."""
        return len(self.commands) - bisect.bisect_right(self.commands, ns)

    def answered_after(self, ns: int) -> int:
        """How many commands stamped after ``ns`` were answered."""
        return len(self.answered) - bisect.bisect_right(self.answered, ns)

    def spin_until(self, predicate, timeout: float) -> bool:
        """Spin until ``predicate()`` holds; False if it still does not after ``timeout``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return bool(predicate())

    def wait_for_log(self, child: ChildProcess, needle: str, timeout: float) -> bool:
        """Like ``child.wait_for``, spinning meanwhile (a probe that is not spun lets
        its queues fill while the children run)."""
        return (
            self.spin_until(
                lambda: needle in child.text() or child.proc.poll() is not None, timeout
            )
            and needle in child.text()
        )

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)

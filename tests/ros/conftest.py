"""Fixtures for the rclpy node tests: one fresh Context per test, no launch.

The environment is made safe *before* rclpy is imported: DDS discovery stays in this
process (ROS_AUTOMATIC_DISCOVERY_RANGE=OFF, whatever the runner chose), a random
ROS_DOMAIN_ID, log files in a temporary folder, and message field checks on
(ROS_PYTHON_CHECK_FIELDS=1).
"""

from __future__ import annotations

import math
import os
import random
import tempfile
import time
from pathlib import Path

# OFF even when the runner exported LOCALHOST (scripts/dev.sh does, for the nodes it
# starts): in-process tests must not hear another job's nodes on this machine.  Tests
# that talk to child processes set LOCALHOST for themselves (child_env, monkeypatch).
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(1, 100)))
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="flrs-ros-logs-"))
# Every generated message class checks its fields (read when the class is imported, so
# before any message import; node processes started by tests inherit it): a Python int
# assigned to a float64 field then raises instead of going out with the wrong bits (the
# Kilted wheels serialize it as a subnormal: 1 arrives as 5e-324).
os.environ["ROS_PYTHON_CHECK_FIELDS"] = "1"

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("flrs_interfaces.msg")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from flrs_interfaces.msg import ContactForces, ContactGeometry  # noqa: E402
from flrs_interfaces.srv import SolveGrasp  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from flrs_ros import qos  # noqa: E402

KEEP_ALL_RELIABLE = qos.reliable(5000)
LATCHED = qos.reliable(1, latched=True)

#: Deadline [s] of a wait for something that takes well under a second on a quiet
#: machine (an answer, a stream tick, a report, a service reply).  It is there to end a
#: hang with a clear message, not to measure speed: a busy machine (load 4-5 on 2 cores)
#: or a reliable sample repaired after a lost packet (Fast DDS heartbeats every 3 s)
#: takes seconds, and that is still a pass.
WAIT_S = 60.0


# --------------------------------------------------------------------------------------
# Independent checks (plain numpy: no flrs_core helpers)
# --------------------------------------------------------------------------------------


def wrench_of(positions, forces) -> np.ndarray:
    """Net wrench (force, moment about the origin) of point forces: sum f, sum p x f."""
    positions = np.asarray(positions, dtype=float)
    forces = np.asarray(forces, dtype=float)
    return np.concatenate([forces.sum(axis=0), np.cross(positions, forces).sum(axis=0)])


def cone_margins(normals, friction, forces) -> np.ndarray:
    """mu (n.f) - |f - (n.f) n| per contact with unit normals (>= 0 inside the cone)."""
    n = np.asarray(normals, dtype=float)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    f = np.asarray(forces, dtype=float)
    fn = np.sum(n * f, axis=1)
    ft = f - fn[:, None] * n
    return np.asarray(friction, dtype=float) * fn - np.linalg.norm(ft, axis=1)


def assert_balances(positions, normals, friction, forces, q, *, rtol=1e-7):
    """W F = Q and every force inside its friction cone."""
    forces = np.asarray(forces, dtype=float)
    scale = max(np.linalg.norm(q), np.linalg.norm(forces), 1e-12)
    np.testing.assert_allclose(wrench_of(positions, forces), q, atol=rtol * scale)
    assert np.all(cone_margins(normals, friction, forces) >= -1e-9 * scale)


def forces_array(msg: ContactForces) -> np.ndarray:
    return np.array([(f.x, f.y, f.z) for f in msg.forces]).reshape(-1, 3)


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def diag_values(array: DiagnosticArray) -> dict:
    return {kv.key: kv.value for kv in array.status[0].values}


# --------------------------------------------------------------------------------------
# Probe node: the "rest of the robot"
# --------------------------------------------------------------------------------------


class Probe(Node):
    """Publishes commands and geometry, records every output of the solver."""

    def __init__(self, context, namespace: str = ""):
        super().__init__("probe", namespace=namespace, context=context)
        self.wrench_pub = self.create_publisher(WrenchStamped, "wrench", KEEP_ALL_RELIABLE)
        self.geometry_pub = self.create_publisher(ContactGeometry, "contact_geometry", LATCHED)
        self.forces = []
        self.answers = {}  # command stamp [ns] -> the ContactForces answering it, in order
        self.markers = []
        self.diagnostics = []
        self.create_subscription(
            ContactForces, "contact_forces", self._on_forces, KEEP_ALL_RELIABLE
        )
        self.create_subscription(MarkerArray, "contact_markers", self.markers.append, LATCHED)
        self.create_subscription(
            DiagnosticArray, "/diagnostics", self.diagnostics.append, KEEP_ALL_RELIABLE
        )
        self.client = self.create_client(SolveGrasp, "solve", qos_profile=qos.SOLVE_SERVICE)
        self._last_stamp = 0

    def _on_forces(self, msg):
        self.forces.append(msg)
        self.answers.setdefault(stamp_ns(msg.command_stamp), []).append(msg)

    def send(self, q, frame_id: str = "", stamp: int | None = None) -> int:
        """Publish a WrenchStamped with a unique stamp (or ``stamp`` [ns] as given);
        returns the stamp [ns]."""
        if stamp is None:
            ns = max(self.get_clock().now().nanoseconds, self._last_stamp + 1)
            self._last_stamp = ns
        else:
            ns = stamp
        msg = WrenchStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.header.frame_id = frame_id
        q = [float(x) for x in q]
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = q[:3]
        msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = q[3:]
        self.wrench_pub.publish(msg)
        return ns

    def answers_to(self, ns: int) -> list:
        """The ContactForces received for the command stamped ``ns``, in arrival order.

        A lookup, not a scan: the tests call it in the predicates of their wait loops,
        and a scan of every output for every command made those loops quadratic; on a
        busy machine they then starved the executor they were waiting on.
        """
        return self.answers.get(ns, [])


class Harness:
    """A Context, the node under test, a probe and one executor."""

    def __init__(self, context, executor, node, probe):
        self.context = context
        self.executor = executor
        self.node = node
        self.probe = probe

    def spin_until(self, predicate, timeout: float = WAIT_S) -> bool:
        """Spin until ``predicate()`` holds; False if it still does not after ``timeout``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return bool(predicate())

    def wait_connected(self, timeout: float = WAIT_S) -> None:
        p = self.probe
        ok = self.spin_until(
            lambda: (
                p.wrench_pub.get_subscription_count() > 0
                and p.count_publishers("contact_forces") > 0
                and p.client.service_is_ready()
            ),
            timeout,
        )
        assert ok, "probe did not discover the solver in time"

    def answer(self, ns: int, timeout: float = WAIT_S) -> ContactForces:
        assert self.spin_until(lambda: self.probe.answers_to(ns), timeout), (
            f"no answer to command {ns} within {timeout} s"
        )
        return self.probe.answers_to(ns)[0]

    def more_forces(self, count: int, timeout: float = WAIT_S) -> list:
        """The next ``count`` contact_forces messages received from now on (stream ticks
        and answers alike)."""
        start = len(self.probe.forces)
        assert self.spin_until(lambda: len(self.probe.forces) >= start + count, timeout), (
            f"fewer than {count} contact_forces messages within {timeout} s"
        )
        return self.probe.forces[start : start + count]

    def stale_after(self, fresh: ContactForces, timeout: float) -> ContactForces:
        """The first STALE_COMMAND output after the answer ``fresh``.

        Checks that nothing but ``fresh`` repeated came between them, and that the node
        called the command stale only once it was older than ``timeout`` by the node's
        own clock (its stamps), which does not depend on how soon this test looks.
        """
        forces, ns = self.probe.forces, stamp_ns(fresh.command_stamp)
        k = next(i for i, m in enumerate(forces) if m is fresh)

        def first_stale():
            return next(
                (
                    i
                    for i in range(k, len(forces))
                    if forces[i].status == ContactForces.STATUS_STALE_COMMAND
                ),
                None,
            )

        assert self.spin_until(lambda: first_stale() is not None), "the command never went stale"
        i = first_stale()
        stale = forces[i]
        assert all(m.converged and stamp_ns(m.command_stamp) == ns for m in forces[k:i])
        assert stamp_ns(stale.command_stamp) == ns
        assert stamp_ns(stale.header.stamp) - ns >= timeout * 1e9
        assert not stale.converged and len(stale.forces) == 0
        return stale

    def call(self, request, timeout: float = WAIT_S):
        future = self.probe.client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), "service call timed out"
        return future.result()

    def next_diagnostics(self, timeout: float = WAIT_S) -> DiagnosticArray:
        """The first diagnostics report the node makes from now on.

        Chosen by its stamp, not by its arrival: a report made before this call but still
        queued to the probe would show counts from before whatever the test just did.
        """
        now_ns = self.node.get_clock().now().nanoseconds
        diagnostics, start = self.probe.diagnostics, len(self.probe.diagnostics)

        def made_since():
            return next(
                (a for a in diagnostics[start:] if stamp_ns(a.header.stamp) >= now_ns), None
            )

        assert self.spin_until(lambda: made_since() is not None, timeout), (
            f"no diagnostics report within {timeout} s"
        )
        return made_since()


@pytest.fixture(scope="session", autouse=True)
def _kernels_loaded():
    """Compile (or load) every numba kernel once, before any node starts: a node started
    on an empty cache would otherwise compile for tens of seconds inside a test's
    start-up deadline (and its children share the cache: NUMBA_CACHE_DIR)."""
    import flrs_core

    flrs_core.warmup()


@pytest.fixture(autouse=True)
def _stop_state_per_test(monkeypatch):
    """Each test starts with no stop signal seen, and what it does to flrs_ros.spin's
    process-wide stop state (signals seen, ROS started, spins begun) is undone after it:
    a test that expects a start-up error to be raised must not see another's signal."""
    from flrs_ros import spin

    monkeypatch.setattr(spin, "_stop_signals", 0)
    monkeypatch.setattr(spin, "_ros_started", spin._ros_started)
    monkeypatch.setattr(spin, "_spins_started", spin._spins_started)


@pytest.fixture
def ros_context():
    """A fresh, initialized rclpy Context; shut down afterwards."""
    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def solver_harness(ros_context):
    """Factory: ``solver_harness(**parameters)`` -> connected Harness with a SolverNode."""
    from flrs_ros.solver_node import SolverNode

    made = []

    def make(namespace: str = "", cli_args=None, **parameters):
        overrides = [
            Parameter(name.replace("__", "."), value=value) for name, value in parameters.items()
        ]
        node = SolverNode(
            context=ros_context,
            namespace=namespace,
            parameter_overrides=overrides,
            cli_args=cli_args,
        )
        probe = Probe(ros_context, namespace=namespace)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(node)
        executor.add_node(probe)
        harness = Harness(ros_context, executor, node, probe)
        made.append(harness)
        harness.wait_connected()
        return harness

    yield make
    for h in made:
        h.executor.shutdown()
        h.probe.destroy_node()
        h.node.destroy_node()
    for h in made:  # whatever the test did, nothing non-finite was published
        assert_finite_outputs(h.probe.forces, h.probe.markers)


@pytest.fixture
def solver(ros_context):
    """Factory: ``solver(**parameters)`` -> a bare SolverNode (the caller spins it);
    shared by test_load_generator, test_bags and test_run_plot."""
    from flrs_ros.solver_node import SolverNode

    made = []

    def make(**params):
        node = SolverNode(
            context=ros_context,
            parameter_overrides=[
                Parameter(k.replace("__", "."), value=v) for k, v in params.items()
            ],
        )
        made.append(node)
        return node

    yield make
    for n in made:
        n.destroy_node()


def non_finite_fields(msg, path: str = "") -> list:
    """Paths of the float fields of a message (recursively) that are NaN or inf."""
    bad = []
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        where = f"{path}.{name}" if path else name
        if isinstance(value, float):
            if not math.isfinite(value):
                bad.append(where)
        elif hasattr(value, "get_fields_and_field_types"):
            bad.extend(non_finite_fields(value, where))
        elif isinstance(value, (list, tuple)) or hasattr(value, "typecode"):
            for i, item in enumerate(value):
                if isinstance(item, float):
                    if not math.isfinite(item):
                        bad.append(f"{where}[{i}]")
                elif hasattr(item, "get_fields_and_field_types"):
                    bad.extend(non_finite_fields(item, f"{where}[{i}]"))
    return bad


def assert_finite_outputs(forces, markers=()) -> None:
    for msg in list(forces) + list(markers):
        bad = non_finite_fields(msg)
        assert not bad, f"non-finite {bad} in a published {type(msg).__name__}: {msg}"


#: The seed's three-contact sphere as the solver's default geometry uses it.
SEED_POSITIONS = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])
SEED_NORMALS = -SEED_POSITIONS
SEED_FRICTION = np.full(3, 0.4)


@pytest.fixture
def ok_interrupted_once(monkeypatch):
    """``rclpy.ok`` raises KeyboardInterrupt on its first call: Python's SIGINT handler
    running inside the ``except`` clause of a node's main that handles a start-up error
    (rclpy's own handler has shut the context down first).  Yields the list of calls."""
    real_ok = rclpy.ok
    calls = []

    def ok_interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt
        return real_ok(*args, **kwargs)

    monkeypatch.setattr(rclpy, "ok", ok_interrupted)
    return calls


@pytest.fixture
def child_env(tmp_path):
    """Environment for node processes: loopback discovery, a fresh random domain."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(random.randint(1, 100))
    env.setdefault("ROS_LOG_DIR", str(tmp_path / "ros-logs"))
    repo = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(
        [repo] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    )
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONFAULTHANDLER"] = "1"  # a crash or a hang's SIGABRT logs the Python stacks
    return env


def pytest_terminal_summary(terminalreporter):
    """Name the node processes that stopped at flrs_ros.spin's stop deadline (a spin
    that never returned after the stop signal: rclpy's lost wake-up), which their tests
    accept as a stop."""
    from node_procs import DEADLINE_STOPS

    if DEADLINE_STOPS:
        terminalreporter.write_sep("-", "node processes stopped at the stop deadline")
        for log in DEADLINE_STOPS:
            terminalreporter.write_line(f"{log}: the spin never returned after the stop signal")

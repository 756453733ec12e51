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
from conftest import WAIT_S
from procs import (
    START_S,
    STOP_S,
    TEARDOWN_FAILURES,
    ChildProcess,
    LoopbackProbe,
    assert_no_shm_left,
    fastdds_shm,
    node_command,
    ros_args,
)

#: The solver's start, the generator's start and discovery, its run, two stops.
pytestmark = [pytest.mark.slow, pytest.mark.timeout(2 * START_S + WAIT_S + 2 * STOP_S + 60)]


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_solver_and_load_generator_processes(tmp_path, child_env, stop_signal):
    shm_before = fastdds_shm()
    solver_cmd = node_command("solver_node", "flrs_ros.solver_node")
    load_cmd = node_command("load_generator_node", "flrs_ros.load_generator_node")
    solver = ChildProcess(
        ros_args(solver_cmd, ["answer_every_command:=true", "command_timeout:=0.0"]),
        child_env,
        tmp_path / "solver.log",
    )
    load = None
    try:
        assert solver.wait_for("ready", START_S), solver.text()
        out = tmp_path / "answers.csv"
        load = ChildProcess(
            ros_args(load_cmd, [f"output:={out}", "rate:=100.0", f"discovery_timeout:={START_S}"]),
            child_env,
            tmp_path / "load.log",
        )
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
    # a normal stop tears both nodes down without an rcl error
    for step in TEARDOWN_FAILURES:
        assert step not in log + summary, log + summary
    # What the two children mapped and nobody maps any more.
    assert_no_shm_left(solver.seen_shm | (load.seen_shm if load is not None else set()), shm_before)


def test_load_generator_without_solver_fails_clearly(tmp_path, child_env):
    load_cmd = node_command("load_generator_node", "flrs_ros.load_generator_node")
    load = subprocess.run(
        ros_args(load_cmd, ["discovery_timeout:=1.0", f"output:={tmp_path / 'none.csv'}"]),
        env=child_env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=START_S,
    )
    assert load.returncode == 2
    assert "no solver found" in load.stdout + load.stderr


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_load_generator_stopped_while_waiting_for_a_solver_exits_0(
    tmp_path, child_env, stop_signal
):
    """Ctrl-C while it waits for a solver is the user's stop, not a failure."""
    load = ChildProcess(
        ros_args(
            node_command("load_generator_node", "flrs_ros.load_generator_node"),
            [f"output:={tmp_path / 'none.csv'}", f"discovery_timeout:={START_S}"],
        ),
        child_env,
        tmp_path / "load.log",
    )
    try:
        assert load.wait_for("waiting for the solver", START_S), load.text()
        code = load.stop(stop_signal, timeout=STOP_S)
    finally:
        load.close()
    text = load.text()
    assert code == 0, text
    assert "Traceback" not in text, text
    assert "stopped before any command was sent" in text, text


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_interrupted_load_generator_still_summarizes(tmp_path, child_env, monkeypatch, stop_signal):
    """Stopped mid-run, the load generator writes what it recorded and exits 0."""
    probe = LoopbackProbe(child_env, monkeypatch, commands=False)  # sees the answers
    solver = ChildProcess(
        ros_args(
            node_command("solver_node", "flrs_ros.solver_node"), ["answer_every_command:=true"]
        ),
        child_env,
        tmp_path / "solver.log",
    )
    try:
        assert probe.wait_for_log(solver, "ready", START_S), solver.text()
        out = tmp_path / "answers.csv"
        load = ChildProcess(
            ros_args(
                node_command("load_generator_node", "flrs_ros.load_generator_node"),
                [
                    f"output:={out}",
                    "rate:=100.0",
                    "duration:=600.0",
                    f"discovery_timeout:={START_S}",
                ],
            ),
            child_env,
            tmp_path / "load.log",
        )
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


def test_a_managed_solver_process_is_driven_through_its_lifecycle_services(
    tmp_path, child_env, monkeypatch
):
    """``solver_node -p autostart:=false`` as a process, configured, activated,
    deactivated and cleaned up from a node in this process, as a lifecycle manager
    would; answered only while active; stopped cleanly by SIGINT."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    from flrs_ros import qos

    shm_before = fastdds_shm()
    probe = LoopbackProbe(child_env, monkeypatch, commands=False)
    node = probe.node
    change = node.create_client(ChangeState, "/solver_node/change_state")
    get = node.create_client(GetState, "/solver_node/get_state")
    wrench = node.create_publisher(WrenchStamped, "wrench", qos.reliable(10))
    reports = []  # the solver's diagnostics, as {key: value}
    node.create_subscription(
        DiagnosticArray,
        "/diagnostics",
        lambda a: reports.extend(
            {kv.key: kv.value for kv in s.values}
            for s in a.status
            if s.name.startswith("/solver_node")
        ),
        qos.reliable(100),
    )
    solver = ChildProcess(
        ros_args(
            node_command("solver_node", "flrs_ros.solver_node"),
            ["autostart:=false", "command_timeout:=0.0"],
        ),
        child_env,
        tmp_path / "solver.log",
    )

    def call(client, request):
        assert probe.spin_until(client.service_is_ready, WAIT_S), solver.text()
        future = client.call_async(request)
        probe.executor.spin_until_future_complete(future, timeout_sec=WAIT_S)
        assert future.done(), f"{client.srv_name} did not answer"
        return future.result()

    def transition(tid) -> bool:
        req = ChangeState.Request()
        req.transition.id = tid
        return call(change, req).success

    def state() -> str:
        return call(get, GetState.Request()).current_state.label

    def send() -> int:
        msg = WrenchStamped()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.wrench.force.x = 1.0
        wrench.publish(msg)
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    try:
        assert probe.wait_for_log(solver, "unconfigured", START_S), solver.text()
        assert state() == "unconfigured"
        assert transition(Transition.TRANSITION_CONFIGURE) and state() == "inactive"
        assert transition(Transition.TRANSITION_ACTIVATE) and state() == "active"
        assert probe.spin_until(lambda: wrench.get_subscription_count() > 0, WAIT_S)
        ns = send()
        assert probe.spin_until(lambda: ns in probe.answered, WAIT_S), solver.text()
        assert transition(Transition.TRANSITION_DEACTIVATE) and state() == "inactive"
        quiet = send()
        # Proof that the command arrived (the solver counts what it takes, in any state)
        # before the check that it was not answered; then one more report, so that an
        # answer published with that report would have had time to arrive too.
        taken = probe.spin_until(
            lambda: any(
                r["commands_received"] == "2" and r["lifecycle_state"] == "inactive"
                for r in reports
            ),
            WAIT_S,
        )
        assert taken, reports[-1:]
        seen = len(reports)
        assert probe.spin_until(lambda: len(reports) > seen, WAIT_S)
        assert quiet not in probe.answered
        assert transition(Transition.TRANSITION_CLEANUP) and state() == "unconfigured"
        assert quiet not in probe.answered
        code = solver.stop(signal.SIGINT, timeout=STOP_S)  # (notes its segments first)
    finally:
        solver.close()
        probe.close()
    log = solver.text()
    assert code == 0, log
    assert "Traceback" not in log, log
    for step in TEARDOWN_FAILURES:
        assert step not in log, log
    # A landing CI run once left this child's Fast DDS segment and ports in /dev/shm
    # (stop 25; not reproduced since): what it mapped and nobody maps any more.
    assert_no_shm_left(solver.seen_shm, shm_before, "the child")


def test_a_hung_child_is_stopped_with_its_python_stacks_in_the_log(tmp_path, child_env):
    """The harness's answer to a child that ignores its stop signal: None from ``stop``,
    the child gone, and its Python stacks in its log (faulthandler, on in child_env), so
    that a hang in CI says where it hung."""
    import sys

    code = (
        "import signal, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "print('ready', flush=True)\n"
        "def stuck_here():\n"
        "    while True:\n"
        "        time.sleep(0.05)\n"
        "stuck_here()\n"
    )
    child = ChildProcess([sys.executable, "-c", code], child_env, tmp_path / "hung.log")
    assert child.wait_for("ready", WAIT_S), child.text()
    assert child.stop(signal.SIGINT, timeout=1.0) is None
    assert child.proc.poll() is not None
    text = child.text()
    assert "Fatal Python error: Aborted" in text and "stuck_here" in text, text

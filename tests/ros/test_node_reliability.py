"""solver_node under malformed input, faults and load (issue: node reliability).

In one process (fixtures of conftest.py): a fuzz run of malformed wrenches, geometries
and service requests with valid traffic in between; a geometry change in the middle of
a command stream; a command publisher that goes away.  Across processes (discovery on
loopback only, children stopped by their own PID: SIGINT, then SIGTERM): a restart of
solver_node under load, clean exits on SIGINT and SIGTERM without leftover shared-memory
files, and a command burst plus concurrent service clients against a solver process
whose RSS is read before and after.

Forces are checked independently of flrs_core: W F = Q and every friction cone with
plain numpy (conftest.assert_balances).

Every wait is for a condition (answers seen, a log line, a process exit) with a deadline
sized for a busy machine (conftest.WAIT_S, procs.START_S, procs.STOP_S); a test's
timeout is above the sum of its deadlines, so that a hang is reported by the wait that
hung.  No test bounds how soon something happens.
"""

from __future__ import annotations

import csv
import signal
import time

import numpy as np
import pytest
import rclpy
from conftest import (
    KEEP_ALL_RELIABLE,
    SEED_FRICTION,
    SEED_NORMALS,
    SEED_POSITIONS,
    WAIT_S,
    assert_balances,
    diag_values,
    forces_array,
    stamp_ns,
)
from flrs_interfaces.msg import ContactForces, ContactGeometry
from flrs_interfaces.srv import SolveGrasp
from geometry_msgs.msg import WrenchStamped
from procs import (
    START_S,
    STOP_S,
    ChildProcess,
    LoopbackProbe,
    assert_no_shm_left,
    fastdds_shm,
    memory_mb,
    node_command,
    own_shm,
    ros_args,
)
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from flrs_ros import conversions as conv

NAN, INF = float("nan"), float("inf")
RNG_SEED = 20240611

#: A four-contact grasp for geometry changes: contacts on the unit sphere, inward normals.
G4_POSITIONS = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
G4_NORMALS = -G4_POSITIONS
G4_FRICTION = np.full(4, 0.5)


def _geometry(positions, normals, friction, engagement=None, frame_id="object"):
    """ContactGeometry from arrays, without the checks of the conversion module."""
    m = len(positions)
    return conv.geometry_from_lists(
        np.asarray(positions, dtype=float).ravel().tolist(),
        np.asarray(normals, dtype=float).ravel().tolist(),
        np.broadcast_to(np.asarray(friction, dtype=float), (m,)).tolist(),
        engagement=[] if engagement is None else list(engagement),
        frame_id=frame_id,
    )


def _seed_geometry(**changes):
    """The seed geometry with one field of one contact replaced: ``changes`` maps
    ``"position"/"normal"/"friction"/"engagement"`` to ``(contact, value)``."""
    p, n = SEED_POSITIONS.copy(), SEED_NORMALS.copy()
    mu, s = SEED_FRICTION.copy(), np.ones(3)
    for field, (i, value) in changes.items():
        {"position": p, "normal": n, "friction": mu, "engagement": s}[field][i] = value
    return _geometry(p, n, mu, s)


def bad_wrenches():
    """(label, wrench, frame_id): every one must be rejected by solver_node."""
    cases = []
    good = np.array([0.3, -0.2, 0.5, 0.05, 0.02, -0.04])
    names = ("fx", "fy", "fz", "tx", "ty", "tz")
    for k, name in enumerate(names):
        for value in (NAN, INF, -INF, 1e300, -1e300):
            q = good.copy()
            q[k] = value
            cases.append((f"{name}={value:g}", q, ""))
    cases.append(("all NaN", np.full(6, NAN), ""))
    cases.append(("frame mismatch", good, "some_other_frame"))
    cases.append(("frame mismatch, NaN", np.full(6, NAN), "world"))
    return cases


def bad_geometries():
    """(label, ContactGeometry): every one must be rejected by solver_node."""
    cases = [("empty contacts", ContactGeometry())]
    many = 5000
    ang = np.linspace(0.0, 2.0 * np.pi, many, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(many)], axis=1)
    cases.append((f"{many} contacts", _geometry(ring, -ring, 0.4)))
    cases.append(("one contact", _geometry(SEED_POSITIONS[:1], SEED_NORMALS[:1], 0.4)))
    cases.append(
        ("coincident contacts", _geometry(SEED_POSITIONS[[0, 0, 2]], SEED_NORMALS[[0, 0, 2]], 0.4))
    )
    cases.append(("zero normal", _seed_geometry(normal=(1, np.zeros(3)))))
    for value in (0.0, -0.4, NAN, INF, 1e300):
        cases.append((f"friction={value:g}", _seed_geometry(friction=(1, value))))
    for value in (-0.5, 1.5, NAN, INF):
        cases.append((f"engagement={value:g}", _seed_geometry(engagement=(2, value))))
    for axis in range(3):
        for value in (NAN, INF, 1e300):
            p = np.zeros(3)
            p[axis] = value
            cases.append(
                (f"position[{axis}]={value:g}", _seed_geometry(position=(0, SEED_POSITIONS[0] + p)))
            )
    for value in (NAN, INF):
        cases.append((f"normal={value:g}", _seed_geometry(normal=(2, np.array([value, 0.0, 0.0])))))
    return cases


def bad_requests():
    """(label, SolveGrasp.Request): every one must be refused by the solve service."""
    cases = []

    def request(q=(0.2, 0.1, 0.3, 0.0, 0.0, 0.0), geometry=None, method=""):
        req = SolveGrasp.Request()
        req.wrench = conv.array_to_wrench(np.zeros(6))
        w = req.wrench
        w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z = map(float, q)
        if geometry is not None:
            req.geometry = geometry
        req.method = method
        return req

    cases.append(("unknown method", request(method="simplex")))
    for value in (NAN, INF, -1e300):
        cases.append((f"wrench torque.z={value:g}", request(q=(0, 0, 1, 0, 0, value))))
    for label, geometry in bad_geometries()[1:6]:
        cases.append((f"geometry: {label}", request(geometry=geometry)))
    return cases


def _random_wrenches(n, seed=RNG_SEED, scale=1.0):
    return np.random.default_rng(seed).uniform(-scale, scale, size=(n, 6))


def _check_valid(msg, q, positions=SEED_POSITIONS, normals=SEED_NORMALS, friction=SEED_FRICTION):
    assert msg.status == ContactForces.STATUS_CONVERGED, (msg.status, msg.message)
    assert msg.converged
    F = forces_array(msg)
    assert F.shape == (len(positions), 3)
    assert_balances(positions, normals, friction, F, q)


# --------------------------------------------------------------------------------------
# In one process
# --------------------------------------------------------------------------------------


@pytest.mark.timeout(3 * WAIT_S)  # ~120 round trips; one may run into its deadline
def test_fuzz_malformed_inputs_are_counted_and_valid_traffic_is_answered(solver_harness):
    h = solver_harness(
        answer_every_command=True, command_timeout=0.0, max_contacts=32, diagnostics_rate=10.0
    )
    node, probe = h.node, h.probe
    valid = iter(_random_wrenches(1000))
    checked = 0

    def valid_round_trip():
        nonlocal checked
        q = next(valid)
        _check_valid(h.answer(probe.send(q)), q)
        checked += 1

    wrenches = bad_wrenches()
    for label, q, frame in wrenches:
        before = node.rejected["wrench"]
        ns = probe.send(q, frame_id=frame)
        valid_round_trip()  # in order from one publisher: the bad one was taken first
        assert node.rejected["wrench"] == before + 1, label
        # Answered, honestly: INVALID_INPUT without forces, never valid.
        answers = probe.answers_to(ns)
        assert answers, f"{label}: a rejected command was not answered"
        assert all(
            m.status == ContactForces.STATUS_INVALID_INPUT
            and not m.converged
            and len(m.forces) == 0
            for m in answers
        ), label

    geometries = bad_geometries()
    for label, geometry in geometries:
        before = node.rejected["geometry"]
        probe.geometry_pub.publish(geometry)
        assert h.spin_until(lambda: node.rejected["geometry"] == before + 1), label
        assert node.grasp.m == 3, f"{label}: the last valid geometry must stay"
        valid_round_trip()

    requests = bad_requests()
    for label, request in requests:
        response = h.call(request)
        assert not response.success, label
        assert response.result.status in (ContactForces.STATUS_INVALID_INPUT,), label
        assert len(response.result.forces) == 0, label
        good = SolveGrasp.Request()
        q = next(valid)
        good.wrench = conv.array_to_wrench(q)
        ok = h.call(good)
        assert ok.success, ok.message
        _check_valid(ok.result, q)
        checked += 1

    tried = len(wrenches) + len(geometries) + len(requests)
    print(
        f"\nfuzz: {tried} malformed inputs tried ({len(wrenches)} wrenches, "
        f"{len(geometries)} geometries, {len(requests)} service requests); "
        f"{checked} valid answers checked in between"
    )
    # The diagnostics count exactly the rejects.
    values = diag_values(h.next_diagnostics())
    assert int(values["rejected_wrench"]) == len(wrenches)
    assert int(values["rejected_geometry"]) == len(geometries)
    assert int(values["rejected_request"]) == len(requests)
    assert int(values["rejected_inputs"]) == tried
    assert int(values["callback_errors"]) == 0
    assert int(values["solver_errors"]) == 0
    assert values["contacts"] == "3"


#: Commands in flight at most in the stream tests: far below the node's command queue
#: (command_queue_depth, 100), so that no command is dropped from a full queue however
#: slowly this machine serves the executor.
IN_FLIGHT = 10


# Deadlines: connect, three phases of WAIT_S each (old geometry, the switch, the switch
# back), and the harness's set-up.
@pytest.mark.timeout(5 * WAIT_S)
def test_geometry_change_mid_stream_is_never_mixed(solver_harness):
    """Commands keep flowing (up to IN_FLIGHT unanswered) while a new geometry arrives:
    every answer is valid for the geometry it reports, no answer for the old geometry
    comes after one for the new, and the stream switches with the answers."""
    # The stream far below the executor's rate under load.  The probe shares the node's
    # executor and takes one message per round, while a late stream tick publishes up to
    # MAX_CATCH_UP + 1: at 200 Hz, with the rounds below 200/s (load 10-14 here), the
    # probe's queue grew without bound (1,800 to 6,400 messages behind after 100 s, on
    # main and on ros-base alike: 0 of 5 passed each) and answers came after WAIT_S.  At
    # 5 Hz it stayed within 46 messages at the same load (9 of 12 passed; the 3 failures,
    # at load 11-14, ran out of a phase's WAIT_S with the node starved of CPU).  The
    # answers are one per command either way; the stream still publishes between them
    # (checked below and in phase 3).
    h = solver_harness(answer_every_command=True, command_timeout=0.0, publish_rate=5.0)
    probe, node = h.probe, h.node
    qs = _random_wrenches(3000, seed=7, scale=0.5)
    sent = []

    def send_paced(deadline):
        # The node answers in order: once the command IN_FLIGHT back is answered, fewer
        # than IN_FLIGHT are in flight.  A command that is never answered ends the
        # phase at its deadline.
        assert time.monotonic() < deadline, f"{len(sent)} commands sent: past the deadline"
        if len(sent) >= IN_FLIGHT:
            ns = sent[-IN_FLIGHT]
            assert h.spin_until(lambda: probe.answers_to(ns), deadline - time.monotonic()), (
                f"command {sent.index(ns)} was never answered"
            )
        assert len(sent) < len(qs), "ran out of wrenches before the node took the geometry"
        sent.append(probe.send(qs[len(sent)]))

    def drain(deadline):
        assert h.spin_until(
            lambda: all(probe.answers_to(ns) for ns in sent), deadline - time.monotonic()
        ), f"{sum(not probe.answers_to(ns) for ns in sent)} of {len(sent)} commands unanswered"

    # Phase 1: 150 commands for the seed geometry, all answered before the switch (two
    # topics have no order between them: "first_new >= 150" below then tests the node,
    # not the queues).
    deadline = time.monotonic() + WAIT_S
    while len(sent) < 150:
        send_paced(deadline)
    drain(deadline)
    # Phase 2: the new geometry, with commands still flowing until the node has taken it
    # and 150 more after that.
    deadline = time.monotonic() + WAIT_S
    probe.geometry_pub.publish(_geometry(G4_POSITIONS, G4_NORMALS, G4_FRICTION))
    taken_at = None
    while taken_at is None or len(sent) < max(300, taken_at + 150):
        send_paced(deadline)
        if taken_at is None and node.grasp.m == 4:
            taken_at = len(sent)
    drain(deadline)
    assert node.grasp.m == 4
    first_new = None
    for k, ns in enumerate(sent):
        msg = probe.answers_to(ns)[0]
        m = len(msg.forces)
        assert m in (3, 4), f"command {k}: {m} forces"
        if m == 4:
            first_new = k if first_new is None else first_new
            _check_valid(msg, qs[k], G4_POSITIONS, G4_NORMALS, G4_FRICTION)
        else:
            assert first_new is None, (
                f"command {k} solved for the old geometry after "
                f"command {first_new} used the new one"
            )
            _check_valid(msg, qs[k])
    assert first_new is not None and first_new >= 150
    # Every message received after the switch (stream ticks too) uses the new geometry.
    order = [len(m.forces) for m in probe.forces if m.status == ContactForces.STATUS_CONVERGED]
    switch = order.index(4)
    assert all(m == 4 for m in order[switch:])
    # Phase 3: after another geometry change, the stream answers the last command for it.
    deadline = time.monotonic() + WAIT_S
    start = len(probe.forces)
    probe.geometry_pub.publish(_geometry(SEED_POSITIONS, SEED_NORMALS, SEED_FRICTION))

    def first_for_seed():
        return next((m for m in probe.forces[start:] if len(m.forces) == 3), None)

    assert h.spin_until(lambda: first_for_seed() is not None, deadline - time.monotonic())
    last = first_for_seed()
    _check_valid(last, qs[len(sent) - 1])
    assert stamp_ns(last.command_stamp) == sent[-1]
    print(
        f"\ngeometry change: {len(sent)} commands, the node took the new geometry while "
        f"command {taken_at} was in flight; first answer for it: command {first_new}"
    )


@pytest.mark.timeout(3 * WAIT_S)
def test_command_publisher_disappears_then_stale(solver_harness):
    timeout = 0.3
    # answer_every_command: the answer checked as fresh is the one made on arrival (on a
    # busy machine the next stream tick may come after 0.3 s).
    h = solver_harness(command_timeout=timeout, publish_rate=50.0, answer_every_command=True)
    commander = Node("commander", context=h.context)
    pub = commander.create_publisher(WrenchStamped, "wrench", KEEP_ALL_RELIABLE)
    h.executor.add_node(commander)
    assert h.spin_until(lambda: pub.get_subscription_count() > 0)
    msg = WrenchStamped()
    msg.header.stamp = conv.ns_to_time(time.time_ns())
    msg.wrench = conv.array_to_wrench([0.2, 0.1, 0.0, 0.0, 0.0, 0.0])
    pub.publish(msg)
    ns = stamp_ns(msg.header.stamp)
    fresh = h.answer(ns)
    assert fresh.converged
    h.executor.remove_node(commander)
    commander.destroy_node()
    # Stale by the node's own clock, after nothing but the fresh answer, and it stays so.
    stale = h.stale_after(fresh, timeout)
    assert stamp_ns(stale.command_stamp) == ns
    assert all(m.status == ContactForces.STATUS_STALE_COMMAND for m in h.more_forces(5))


# --------------------------------------------------------------------------------------
# Across processes
# --------------------------------------------------------------------------------------


def _solver(env, log, *params, probe: LoopbackProbe | None = None) -> ChildProcess:
    """A solver_node child that has said "ready" (the probe, if given, spins meanwhile)."""
    child = ChildProcess(
        ros_args(node_command("solver_node", "flrs_ros.solver_node"), params), env, log
    )
    ready = (
        probe.wait_for_log(child, "ready", START_S)
        if probe is not None
        else child.wait_for("ready", START_S)
    )
    if not ready:
        child.close()
        pytest.fail(f"solver_node did not start within {START_S} s:\n{child.text()}")
    return child


#: Commands sent into the gap before the second solver starts: at 200 Hz at least
#: 0.5 s of the generator's schedule, longer than its gap_timeout (0.3 s).
GAP_COMMANDS = 100


@pytest.mark.slow
# Deadlines: two solver starts and the generator's discovery (START_S each), answers
# before and after the restart and the commands in the gap (WAIT_S each), three stops.
@pytest.mark.timeout(3 * START_S + 3 * WAIT_S + 3 * STOP_S + 60)
def test_solver_restart_under_load_gap_reported_and_answers_resume(
    tmp_path, child_env, monkeypatch
):
    """The load generator streams at 200 Hz while solver_node is stopped and a new one
    started.  The commands sent while no solver ran are reported lost in a gap, the
    generator says answers resumed, and every answer after the restart is valid.

    Each step waits for what it needs (answers seen, commands sent into the gap, "ready")
    instead of for a time, so a slow start on a busy machine only makes the gap longer.
    A probe in this process watches the commands and answers (loopback, same domain).
    """
    params = ("answer_every_command:=true", "command_timeout:=0.0")
    probe = LoopbackProbe(child_env, monkeypatch)
    first = second = load = None
    out = tmp_path / "restart.csv"
    load_cmd = node_command("load_generator_node", "flrs_ros.load_generator_node")
    try:
        first = _solver(child_env, tmp_path / "solver1.log", *params, probe=probe)
        # duration: an upper bound only (the test stops it with SIGINT when done).
        load = ChildProcess(
            ros_args(
                load_cmd,
                [
                    "rate:=200.0",
                    "duration:=600.0",
                    "sequence:=random",
                    "count:=5000",
                    "answer_timeout:=2.0",
                    f"discovery_timeout:={START_S}",
                    "gap_timeout:=0.3",
                    f"output:={out}",
                ],
            ),
            child_env,
            tmp_path / "load.log",
        )
        assert probe.wait_for_log(load, "solver found", START_S), load.text()
        # Answers flow before the fault.
        assert probe.spin_until(lambda: len(probe.answered) >= 300, WAIT_S), (
            f"{len(probe.answered)} commands answered before the fault\n{load.text()}"
        )
        code = first.stop(signal.SIGINT, timeout=STOP_S)
        assert code == 0, first.text()
        assert "Traceback" not in first.text()
        stopped_ns = time.time_ns()  # no solver runs from here ...
        assert load.proc.poll() is None, load.text()
        assert probe.spin_until(lambda: probe.commands_after(stopped_ns) >= GAP_COMMANDS, WAIT_S), (
            "the load generator stopped sending"
        )
        restart_ns = time.time_ns()  # ... to here (a new solver gets no older command)
        second = _solver(child_env, tmp_path / "solver2.log", *params, probe=probe)
        # Answers resume.
        assert probe.spin_until(lambda: probe.answered_after(restart_ns) >= 300, WAIT_S), (
            f"{probe.answered_after(restart_ns)} commands answered after the restart"
        )
        code_load = load.stop(signal.SIGINT, timeout=STOP_S)
        code2 = second.stop(signal.SIGINT, timeout=STOP_S)
    finally:
        for child in (load, first, second):
            if child is not None:
                child.close()
        probe.close()
    summary = load.text()
    assert code_load == 0, summary
    assert code2 == 0, second.text()
    assert "Traceback" not in second.text()
    assert "answers resumed" in summary, summary
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    stamps = [int(r["stamp_ns"]) for r in rows]
    before = [r for r, ns in zip(rows, stamps) if ns < stopped_ns]
    gap = [r for r, ns in zip(rows, stamps) if stopped_ns < ns < restart_ns]
    after = [r for r, ns in zip(rows, stamps) if ns > restart_ns]
    assert sum(r["outcome"] == "answered" for r in before) > 200  # answered before the fault
    # Sent while no solver ran: none answered, all reported lost (in a gap), not superseded.
    assert len(gap) >= GAP_COMMANDS
    assert all(r["outcome"] == "lost" for r in gap), {r["outcome"] for r in gap}
    answered_after = [r for r in after if r["outcome"] == "answered"]
    assert len(answered_after) > 200  # and again after the restart
    # Every answer after the restart is valid for the seed geometry.
    for r in answered_after:
        q = [float(r[k]) for k in ("fx", "fy", "fz", "tx", "ty", "tz")]
        F = np.array([[float(r[f"f{j}_{a}"]) for a in "xyz"] for j in range(3)])
        assert r["converged"] == "1"
        assert_balances(SEED_POSITIONS, SEED_NORMALS, SEED_FRICTION, F, q)
    outcomes = [r["outcome"] for r in rows]
    first_lost = outcomes.index("lost")
    resumed = next(i for i in range(first_lost, len(rows)) if outcomes[i] == "answered")
    gap_ms = (stamps[resumed] - stamps[first_lost]) / 1e6
    print(
        f"\nrestart: {len(rows)} commands, {len(gap)} sent with no solver running; gap "
        f"{gap_ms:.0f} ms ({outcomes.count('lost')} lost), answers resumed at command "
        f"{resumed}"
    )


@pytest.mark.slow
@pytest.mark.timeout(START_S + WAIT_S + STOP_S + 60)
@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_stop_signal_exits_cleanly_without_shm_leftovers(tmp_path, child_env, stop_signal):
    shm_before = fastdds_shm()
    solver = _solver(child_env, tmp_path / "solver.log")
    try:
        deadline = time.monotonic() + WAIT_S
        own = own_shm(solver.pid)
        while not own and time.monotonic() < deadline:  # the transport maps lazily
            time.sleep(0.1)  # polling another process's /proc entries
            own = own_shm(solver.pid)
        code = solver.stop(stop_signal, timeout=STOP_S)
    finally:
        solver.close()
    log = solver.text()
    assert code == 0, log
    assert "Traceback" not in log, log
    # Its own segments are gone; port files shared with other participants may stay
    # while another process still uses them, and files that were there before the test
    # are not the solver's (a solver killed by an earlier run left a port file that this
    # one reused and left again: seen once in CI).
    assert_no_shm_left(own, shm_before, f"the solver (pid {solver.pid})")


@pytest.mark.slow
# Deadlines: the solver's start, discovery, two service rounds, the burst's last answer,
# the stop.
@pytest.mark.timeout(START_S + 4 * WAIT_S + STOP_S + 60)
def test_burst_and_concurrent_service_clients(tmp_path, child_env, monkeypatch):
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID"):
        monkeypatch.setenv(key, child_env[key])
    solver = _solver(
        child_env, tmp_path / "solver.log", "publish_rate:=100.0", "command_timeout:=0.0"
    )
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("burst_probe", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    answers = []
    pub = node.create_publisher(WrenchStamped, "wrench", KEEP_ALL_RELIABLE)
    node.create_subscription(ContactForces, "contact_forces", answers.append, KEEP_ALL_RELIABLE)
    clients = [node.create_client(SolveGrasp, "solve") for _ in range(4)]

    def spin_until(predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not predicate():
            executor.spin_once(timeout_sec=0.01)
        return predicate()

    def serve(calls_each, wrenches):
        """Four clients, each with one call in flight at a time; returns the answers."""
        results = {}
        pending = {}

        def launch(c, k):
            req = SolveGrasp.Request()
            req.wrench = conv.array_to_wrench(wrenches[k])
            pending[c] = (k, clients[c].call_async(req))

        for c in range(4):
            launch(c, c * calls_each)

        def step():
            for c, (k, fut) in list(pending.items()):
                if fut.done():
                    results[k] = fut.result()
                    del pending[c]
                    if k + 1 < (c + 1) * calls_each:
                        launch(c, k + 1)
            return not pending

        assert spin_until(step, WAIT_S), f"{len(results)} of {4 * calls_each} answered"
        return results

    try:
        assert spin_until(
            lambda: (
                pub.get_subscription_count() > 0
                and all(c.service_is_ready() for c in clients)
                and node.count_publishers("contact_forces") > 0
            ),
            WAIT_S,
        )
        serve(10, _random_wrenches(40, seed=1))  # warm the service path before measuring
        rss_before = memory_mb(solver.pid)["VmRSS"]

        # Burst: as fast as this process can publish (aimed at 20 kHz), for 2 s.
        msg = WrenchStamped()
        qs = _random_wrenches(1000, seed=2).tolist()
        n, t0 = 0, time.perf_counter()
        last_ns = 0
        while n < 40000 and time.perf_counter() - t0 < 2.0:
            last_ns = max(time.time_ns(), last_ns + 1)
            conv.set_time(msg.header.stamp, last_ns)
            f, t = msg.wrench.force, msg.wrench.torque
            f.x, f.y, f.z, t.x, t.y, t.z = qs[n % 1000]
            pub.publish(msg)
            n += 1
        burst_s = time.perf_counter() - t0
        last_q = qs[(n - 1) % 1000]
        # The stream answers the latest command of the burst.
        assert spin_until(
            lambda: any(stamp_ns(m.command_stamp) == last_ns for m in answers), WAIT_S
        ), "the last command of the burst was not answered"
        latest = next(m for m in answers if stamp_ns(m.command_stamp) == last_ns)
        _check_valid(latest, np.array(last_q))

        # Concurrent service clients: 4 x 200 calls, every one answered and valid.
        wrenches = _random_wrenches(800, seed=3)
        results = serve(200, wrenches)
        assert sorted(results) == list(range(800))
        for k, response in results.items():
            assert response.success, response.message
            _check_valid(response.result, wrenches[k])
        assert solver.proc.poll() is None, solver.text()
        rss_after = memory_mb(solver.pid)["VmRSS"]
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        code = solver.stop(signal.SIGINT, timeout=STOP_S)
    growth_mb = rss_after - rss_before
    print(
        f"\nburst: {n} commands in {burst_s:.2f} s ({n / burst_s:.0f} Hz); 800 service "
        f"calls answered; solver RSS {rss_before:.1f} -> {rss_after:.1f} MB"
    )
    assert growth_mb < 30.0, f"solver RSS grew by {growth_mb:.1f} MB"
    assert code == 0, solver.text()
    assert "Traceback" not in solver.text()


def test_the_nodes_wrench_limit_is_the_cores():
    """conversions refuses wrenches beyond flrs_core's own limit, the same object."""
    from flrs_core import constants

    assert conv.WRENCH_LIMIT is constants.MAGNITUDE_LIMIT

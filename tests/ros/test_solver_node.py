"""In-process tests of solver_node: one Context per test, a probe node, one executor.

Waits are conditions with the harness's deadline (conftest.WAIT_S), sized for a busy
machine; no test bounds how soon something happens.  Where a command must still be fresh
when its answer is checked, command_timeout is 0 (never stale) or the answer is the
immediate one of answer_every_command: on a busy machine the next stream tick can come
after a short timeout.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from conftest import (
    SEED_FRICTION,
    SEED_NORMALS,
    SEED_POSITIONS,
    WAIT_S,
    assert_balances,
    diag_values,
    forces_array,
    stamp_ns,
)
from diagnostic_msgs.msg import DiagnosticStatus
from flrs_interfaces.msg import Contact, ContactForces, ContactGeometry
from flrs_interfaces.srv import SolveGrasp
from geometry_msgs.msg import Point, Vector3
from rclpy.parameter import Parameter
from visualization_msgs.msg import Marker

from flrs_ros import conversions as conv
from flrs_ros.params import find_config, packaged_defaults
from flrs_ros.solver_node import THROTTLE_S

#: One wait may run into its deadline and fail with its own message before this ends it.
pytestmark = pytest.mark.timeout(3 * WAIT_S)

Q1 = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
Q2 = np.array([0.3, -0.8, 0.2, 0.05, 0.0, 0.1])

# A four-contact grasp (seed's sphere angles, first four) in another frame.
_ANG = np.deg2rad([(90, 0), (0, -90), (-90, 0), (0, 45)])
FOUR_POSITIONS = 0.05 * np.column_stack(
    [
        np.sin(_ANG[:, 0]) * np.cos(_ANG[:, 1]),
        np.sin(_ANG[:, 1]),
        np.cos(_ANG[:, 0]) * np.cos(_ANG[:, 1]),
    ]
)
FOUR_NORMALS = -FOUR_POSITIONS / 0.05
FOUR_FRICTION = np.array([0.5, 0.5, 0.6, 0.7])


def geometry(positions, normals, friction, frame_id="cup"):
    msg = ContactGeometry()
    msg.header.frame_id = frame_id
    msg.contacts = [
        Contact(
            position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            normal=Vector3(x=float(n[0]), y=float(n[1]), z=float(n[2])),
            friction=float(mu),
        )
        for p, n, mu in zip(positions, normals, friction)
    ]
    return msg


def warnings_in(capfd, needle: str) -> list:
    """The WARN lines of the node's console log (rcutils writes it to this process's
    stderr, which pytest's caplog does not see) that contain ``needle``, since the last
    call."""
    out, err = capfd.readouterr()
    return [line for line in (out + err).splitlines() if "[WARN]" in line and needle in line]


# --------------------------------------------------------------------------------------
# The stream
# --------------------------------------------------------------------------------------


def test_no_command_before_first_wrench(solver_harness):
    h = solver_harness()
    assert h.spin_until(lambda: len(h.probe.forces) >= 3)
    for msg in h.probe.forces:
        assert msg.status == ContactForces.STATUS_NO_COMMAND
        assert not msg.converged
        assert len(msg.forces) == 0


def test_default_geometry_answer_is_repeated_by_the_stream(solver_harness):
    h = solver_harness(publish_rate=50.0, command_timeout=0.0)
    ns = h.probe.send(Q1)
    msg = h.answer(ns)
    assert msg.status == ContactForces.STATUS_CONVERGED and msg.converged
    assert msg.header.frame_id == "object"
    assert len(msg.forces) == 3 and len(msg.friction_margin) == 3
    F = forces_array(msg)
    assert_balances(SEED_POSITIONS, SEED_NORMALS, SEED_FRICTION, F, Q1)
    assert math.isclose(msg.force_norm, np.linalg.norm(F), rel_tol=1e-12)
    assert msg.solve_time > 0.0 and msg.method in ("flrs", "optimal", "clarabel")

    # The stream repeats the latest answer, solved once: the same command, the same
    # header stamp (the solve's), the same forces.  (How often it publishes is a
    # measurement: benchmarks/bench_nodes.py.)
    window = h.more_forces(10)
    assert all(stamp_ns(m.command_stamp) == ns for m in window)
    assert {stamp_ns(m.header.stamp) for m in window} == {stamp_ns(msg.header.stamp)}
    assert all(forces_array(m).tolist() == F.tolist() for m in window)


def test_new_command_is_solved(solver_harness):
    h = solver_harness(command_timeout=0.0)
    h.answer(h.probe.send(Q1))
    msg = h.answer(h.probe.send(Q2))
    assert msg.converged
    assert_balances(SEED_POSITIONS, SEED_NORMALS, SEED_FRICTION, forces_array(msg), Q2)


def test_geometry_topic_replaces_default(solver_harness):
    h = solver_harness(command_timeout=0.0)
    h.probe.geometry_pub.publish(geometry(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, "cup"))
    assert h.spin_until(lambda: h.node.grasp.m == 4)
    msg = h.answer(h.probe.send(Q2, frame_id="cup"))
    assert msg.converged and msg.header.frame_id == "cup"
    assert_balances(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, forces_array(msg), Q2)
    # An empty frame_id means the geometry frame.
    msg = h.answer(h.probe.send(Q1))
    assert msg.converged
    assert_balances(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, forces_array(msg), Q1)


def test_parameter_change_keeps_the_geometry_received_on_the_topic(solver_harness):
    """Review finding: setting max_contacts or a geometry.* parameter used to put the
    default geometry back in place of the latched one from contact_geometry."""
    h = solver_harness(command_timeout=0.0)
    h.probe.geometry_pub.publish(geometry(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, "cup"))
    assert h.spin_until(lambda: h.node.grasp.m == 4)
    for change in (
        [Parameter("max_contacts", value=10)],
        [Parameter("geometry.frame_id", value="palm")],
    ):
        (res,) = h.node.set_parameters(change)
        assert res.successful, res.reason
        msg = h.answer(h.probe.send(Q2, frame_id="cup"))
        assert msg.converged and msg.header.frame_id == "cup" and len(msg.forces) == 4
        assert_balances(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, forces_array(msg), Q2)
    # A contact limit below the geometry in use is refused, with the reason.
    (res,) = h.node.set_parameters([Parameter("max_contacts", value=3)])
    assert not res.successful and "geometry in use" in res.reason
    assert h.node.grasp.m == 4


def test_geometry_without_frame_id_is_rejected(solver_harness):
    h = solver_harness()
    h.probe.geometry_pub.publish(geometry(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, ""))
    assert h.spin_until(lambda: h.node._rejected["geometry"] >= 1)
    assert h.node.grasp.m == 3 and h.node._frame_id == "object"


def test_geometry_published_before_solver_starts_is_received(ros_context, solver_harness):
    """TRANSIENT_LOCAL: a geometry latched before the solver exists still arrives."""
    from conftest import Probe

    early = Probe(ros_context)
    early.geometry_pub.publish(geometry(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, "cup"))
    h = solver_harness()
    h.executor.add_node(early)
    assert h.spin_until(lambda: h.node.grasp.m == 4)
    h.executor.remove_node(early)
    early.destroy_node()


def test_namespace_per_hand(solver_harness):
    h = solver_harness(namespace="left_hand", command_timeout=0.0)
    names = dict(h.node.get_topic_names_and_types())
    assert "/left_hand/contact_forces" in names and "/left_hand/wrench" in names
    assert any(n == "/left_hand/solve" for n, _ in h.node.get_service_names_and_types())
    assert h.answer(h.probe.send(Q1)).converged


# --------------------------------------------------------------------------------------
# Bad input: rejected, counted, output unchanged, node alive
# --------------------------------------------------------------------------------------


def _rejected_in_diagnostics(h, key):
    return int(diag_values(h.next_diagnostics())[key])


def _rejected_answer(h, ns: int, *needles) -> ContactForces:
    """The answer to the rejected command ``ns``: INVALID_INPUT with its stamp and the
    reason; from it on, the stream answers that command only (the older one is no longer
    valid)."""
    answer = h.answer(ns)
    assert answer.status == ContactForces.STATUS_INVALID_INPUT, answer
    assert not answer.converged and len(answer.forces) == 0
    for needle in needles:
        assert needle in answer.message, answer.message
    later = h.more_forces(4)
    assert all(
        stamp_ns(m.command_stamp) == ns and m.status == ContactForces.STATUS_INVALID_INPUT
        for m in later
    ), [(m.status, stamp_ns(m.command_stamp)) for m in later]
    return answer


@pytest.mark.parametrize(
    "bad, reason",
    [
        ([float("nan"), 0, 0, 0, 0, 0], "finite"),
        ([0, 0, float("inf"), 0, 0, 0], "finite"),
        ([0, 0, 0, 0, -float("inf"), 0], "finite"),
        ([5e-324, 0, 0, 0, 0, 0], "Python int"),  # an int 1 sent without field checks
        ([0, 0, 0, 1e51, 0, 0], "limit"),
    ],
)
def test_rejected_wrench_is_answered_and_ends_the_older_command(solver_harness, bad, reason):
    h = solver_harness(command_timeout=0.0, diagnostics_rate=5.0)
    good = h.probe.send(Q1)
    assert h.answer(good).converged
    _rejected_answer(h, h.probe.send(bad), reason, "rejected")
    values = diag_values(h.next_diagnostics())
    assert values["rejected_wrench"] == "1"
    assert reason in values["last_rejected_wrench"], values
    assert h.answer(h.probe.send(Q2)).converged  # still alive


def test_wrench_in_other_frame_rejected(solver_harness, capfd):
    h = solver_harness(command_timeout=0.0, diagnostics_rate=5.0)
    good = h.probe.send(Q1, frame_id="object")  # same frame as the geometry: fine
    assert h.answer(good).converged
    warnings_in(capfd, "")  # forget the start-up output
    bad = h.probe.send(Q2, frame_id="world")
    _rejected_answer(h, bad, "'world'", "'object'")
    (warning,) = warnings_in(capfd, "rejected wrench")
    assert "'world'" in warning and "'object'" in warning, warning
    assert _rejected_in_diagnostics(h, "rejected_wrench") == 1


def _seed_with(**change):
    pos, nrm, mu = SEED_POSITIONS.copy(), SEED_NORMALS.copy(), SEED_FRICTION.copy()
    if "normal" in change:
        nrm[1] = change["normal"]
    if "position" in change:
        pos[2] = change["position"]
    if "friction" in change:
        mu[0] = change["friction"]
    msg = geometry(pos, nrm, mu, "object")
    if "engagement" in change:
        msg.contacts[0].engagement = change["engagement"]
    return msg


def _many(n):
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pos = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(n)])
    return geometry(pos, -pos, np.full(n, 0.5), "object")


@pytest.mark.parametrize(
    "bad, reason",
    [
        (ContactGeometry(), "empty"),
        (_seed_with(normal=[0.0, 0.0, 0.0]), "zero length"),
        (_seed_with(friction=0.0), "friction"),
        (_seed_with(friction=-0.3), "friction"),
        (_seed_with(position=[float("nan"), 0.0, 0.0]), "finite"),
        (_seed_with(normal=[0.0, float("inf"), 0.0]), "finite"),
        (_seed_with(position=[1.0, 0.0, 0.0]), "coincide"),
        (_many(2000), "max_contacts"),
        (_seed_with(engagement=5e-324), "Python int"),  # engagement=1 sent without checks
        # issue #12: a geometry of 1e45 m was a SOLVER_ERROR; now the documented limit
        (geometry(SEED_POSITIONS * 1e45, SEED_NORMALS, SEED_FRICTION, "object"), "POSITION_LIMIT"),
    ],
)
def test_bad_geometry_rejected(solver_harness, bad, reason, capfd):
    """Answered once with the geometry's stamp and the reason; the previous geometry
    stays in force, and so do the answers to the current command."""
    h = solver_harness(command_timeout=0.0, diagnostics_rate=5.0, max_contacts=32)
    good = h.probe.send(Q1)
    before = h.answer(good)
    grasp_before = h.node.grasp
    warnings_in(capfd, "")  # forget the start-up output
    geo_ns = good + 12345  # a stamp no command has
    bad.header.stamp = conv.ns_to_time(geo_ns)
    h.probe.geometry_pub.publish(bad)
    answer = h.answer(geo_ns)
    assert answer.status == ContactForces.STATUS_INVALID_INPUT and len(answer.forces) == 0
    assert "contact_geometry rejected" in answer.message and reason in answer.message
    assert h.node.grasp is grasp_before
    (warning,) = warnings_in(capfd, "rejected geometry")  # with the reason
    assert reason in warning, warning
    after = [m for m in h.more_forces(6) if stamp_ns(m.command_stamp) != geo_ns]
    assert after and all(stamp_ns(m.command_stamp) == good and m.converged for m in after)
    assert forces_array(after[-1]).tolist() == forces_array(before).tolist()
    values = diag_values(h.next_diagnostics())
    assert values["rejected_geometry"] == "1" and reason in values["last_rejected_geometry"]
    with pytest.raises(conv.ConversionError, match=reason):
        conv.geometry_to_grasp(bad, max_contacts=32)
    assert h.answer(h.probe.send(Q2)).converged


@pytest.mark.parametrize("kind", ["wrench", "geometry"])
def test_rejections_are_warned_throttled(solver_harness, capfd, monkeypatch, kind):
    """Two bad inputs in quick succession: both rejected and counted, one warning.  Once
    the throttle interval has passed, the next bad input is warned about again."""
    h = solver_harness(command_timeout=0.0)
    bad = {
        "wrench": [
            lambda: h.probe.send([float("nan")] * 6),
            lambda: h.probe.send(Q1, frame_id="world"),
            lambda: h.probe.send([0.0, float("inf"), 0.0, 0.0, 0.0, 0.0]),
        ],
        "geometry": [
            lambda: h.probe.geometry_pub.publish(_seed_with(friction=0.0)),
            lambda: h.probe.geometry_pub.publish(_seed_with(normal=[0.0] * 3)),
            lambda: h.probe.geometry_pub.publish(ContactGeometry()),
        ],
    }[kind]
    spans = []  # (before, after) each rejection [monotonic s]: the log call is in between
    reject = h.node._reject

    def timed_reject(*args):
        t = time.monotonic()
        reject(*args)
        spans.append((t, time.monotonic()))

    monkeypatch.setattr(h.node, "_reject", timed_reject)
    warnings_in(capfd, "")  # forget the start-up output

    def rejected(n):
        assert h.spin_until(lambda: h.node.rejected[kind] == n)

    bad[0]()
    if kind == "geometry":
        rejected(1)  # the geometry subscription keeps one sample: one at a time
    bad[1]()
    rejected(2)
    if spans[1][1] - spans[0][0] >= THROTTLE_S:
        pytest.skip(
            "the machine stalled for longer than the throttle interval between "
            "two callbacks: no quick succession to test in this run"
        )
    (warning,) = warnings_in(capfd, f"rejected {kind}")
    assert ("finite" if kind == "wrench" else "friction") in warning, warning
    # After the interval (by this test's clock, which ticks with the logger's), the next
    # bad input is warned about again.
    assert h.spin_until(lambda: time.monotonic() > spans[0][1] + THROTTLE_S)
    bad[2]()
    rejected(3)
    (warning,) = warnings_in(capfd, f"rejected {kind}")
    assert ("finite" if kind == "wrench" else "empty") in warning, warning


def test_solver_exception_is_counted_not_raised(solver_harness, monkeypatch):
    import flrs_core

    h = solver_harness(command_timeout=0.0, diagnostics_rate=5.0)

    def broken(*args, **kwargs):
        raise RuntimeError("kernel exploded")

    monkeypatch.setattr(flrs_core.Solver, "solve", broken)  # the node's Solvers
    msg = h.answer(h.probe.send(Q1))
    assert msg.status == ContactForces.STATUS_SOLVER_ERROR and not msg.converged
    assert "kernel exploded" in msg.message
    report = h.next_diagnostics()
    assert report.status[0].level == DiagnosticStatus.ERROR
    assert int(diag_values(report)["solver_errors"]) == 1
    monkeypatch.undo()
    assert h.answer(h.probe.send(Q2)).converged


# --------------------------------------------------------------------------------------
# Timeout and answer_every_command
# --------------------------------------------------------------------------------------


def test_stale_command_after_timeout(solver_harness):
    timeout = 0.3
    # answer_every_command: the answer checked as fresh is the one made on arrival.
    h = solver_harness(command_timeout=timeout, answer_every_command=True)
    ns = h.probe.send(Q1)
    fresh = h.answer(ns)
    assert fresh.converged
    stale = h.stale_after(fresh, timeout)
    assert "old" in stale.message
    # It stays stale while no command comes.
    assert all(m.status == ContactForces.STATUS_STALE_COMMAND for m in h.more_forces(5))

    # The markers stop showing the forces of the stale command.
    def arrows_deleted():
        if not h.probe.markers:
            return False
        arrows = [m for m in h.probe.markers[-1].markers if m.ns == "contact_forces"]
        return bool(arrows) and all(m.action == Marker.DELETE for m in arrows)

    assert h.spin_until(arrows_deleted)
    # A fresh command is answered again.
    assert h.answer(h.probe.send(Q2)).converged


def test_answer_every_command_answers_a_whole_burst(solver_harness):
    h = solver_harness(
        answer_every_command=True, publish_rate=2.0, command_queue_depth=200, command_timeout=0.0
    )
    rng = np.random.default_rng(3)
    burst = [h.probe.send(q) for q in rng.uniform(-1, 1, size=(100, 6))]
    assert h.spin_until(lambda: all(h.probe.answers_to(ns) for ns in burst))
    answered = {stamp_ns(m.command_stamp) for m in h.probe.forces}
    assert set(burst) <= answered


def test_timer_mode_supersedes_a_burst(solver_harness):
    """Without answer_every_command only the latest command of a burst is answered."""
    h = solver_harness(
        answer_every_command=False, publish_rate=5.0, command_queue_depth=200, command_timeout=0.0
    )
    burst = [h.probe.send(q) for q in np.random.default_rng(4).uniform(-1, 1, (50, 6))]
    assert h.spin_until(lambda: h.probe.answers_to(burst[-1]))
    answered = {stamp_ns(m.command_stamp) for m in h.probe.forces} & set(burst)
    assert burst[-1] in answered and len(answered) < len(burst)


# --------------------------------------------------------------------------------------
# Service
# --------------------------------------------------------------------------------------


def _request(q, geometry_msg=None, method=""):
    req = SolveGrasp.Request()
    req.wrench = conv.array_to_wrench(q)
    if geometry_msg is not None:
        req.geometry = geometry_msg
    req.method = method
    return req


def test_service_uses_current_geometry(solver_harness):
    h = solver_harness()
    res = h.call(_request(Q2))
    assert res.success and res.result.converged
    assert res.result.status == ContactForces.STATUS_CONVERGED
    assert_balances(SEED_POSITIONS, SEED_NORMALS, SEED_FRICTION, forces_array(res.result), Q2)
    # The stream is independent of the service: still no command.
    assert all(m.status == ContactForces.STATUS_NO_COMMAND for m in h.more_forces(3))


@pytest.mark.parametrize("method", ["flrs", "optimal", "clarabel", "auto"])
def test_service_with_given_geometry_and_method(solver_harness, method):
    if method in ("optimal", "clarabel"):
        pytest.importorskip("flrs_core.exact")
    if method == "clarabel":
        pytest.importorskip("clarabel")
    h = solver_harness()
    res = h.call(_request(Q1, geometry(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION), method))
    assert res.success, res.message
    assert res.result.header.frame_id == "cup"
    assert_balances(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, forces_array(res.result), Q1)
    if method != "auto":
        assert res.result.method == method
    assert h.node.grasp.m == 3  # the node's own geometry is unchanged


@pytest.mark.parametrize(
    "req, reason",
    [
        (_request([float("nan"), 0, 0, 0, 0, 0]), "finite"),
        (_request(Q1, method="simplex"), "simplex"),
        (_request(Q1, _seed_with(friction=0.0)), "friction"),
        (_request(Q1, _many(100)), "max_contacts"),
        # issue #12: the same rules as the contact_geometry topic
        (_request(Q1, geometry(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, "")), "frame_id"),
        (
            _request(Q1, geometry(SEED_POSITIONS * 1e45, SEED_NORMALS, SEED_FRICTION)),
            "POSITION_LIMIT",
        ),
    ],
)
def test_service_refuses_bad_requests(solver_harness, req, reason):
    h = solver_harness()
    res = h.call(req)
    assert not res.success
    assert reason in res.message
    assert res.result.status == ContactForces.STATUS_INVALID_INPUT
    assert h.node.rejected["request"] == 1
    assert h.call(_request(Q1)).success  # still serving


def test_service_answers_every_request_of_a_burst(solver_harness):
    """25 requests issued before the node gets to run: every one is answered (rclpy's
    default services QoS would drop the oldest 15 unanswered)."""
    h = solver_harness(command_timeout=0.0)
    wrenches = np.random.default_rng(6).uniform(-1, 1, (25, 6))
    futures = [h.probe.client.call_async(_request(q)) for q in wrenches]
    assert h.spin_until(lambda: all(f.done() for f in futures)), (
        f"unanswered: {[i for i, f in enumerate(futures) if not f.done()]}"
    )
    for f, q in zip(futures, wrenches):
        res = f.result()
        assert res.success, res.message
        assert_balances(SEED_POSITIONS, SEED_NORMALS, SEED_FRICTION, forces_array(res.result), q)


# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------


def test_valid_parameter_change_is_used(solver_harness):
    h = solver_harness(method="flrs", command_timeout=0.0)
    msg = h.answer(h.probe.send(Q2))
    assert msg.method == "flrs" and msg.iterations > 1
    (res,) = h.node.set_parameters([Parameter("flrs.max_iterations", value=1)])
    assert res.successful, res.reason
    # The parameter change re-solves the current command with the new option.
    start = len(h.probe.forces)
    assert h.spin_until(lambda: any(m.iterations <= 1 for m in h.probe.forces[start:]))
    latest = h.probe.forces[-1]
    assert latest.iterations <= 1
    if latest.status != ContactForces.STATUS_CONVERGED:
        assert not latest.converged


def test_exact_options_reach_the_solver(solver_harness):
    """method optimal with weights and a cone shift; the warm start is kept per grasp."""
    pytest.importorskip("flrs_core.exact")
    h = solver_harness(method="optimal", command_timeout=0.0)
    plain = h.answer(h.probe.send(Q2))
    assert plain.method == "optimal" and plain.converged
    again = h.answer(h.probe.send(Q2))
    assert again.converged
    # The dual of an optimal solve is the next warm start: the same wrench again takes
    # fewer Newton iterations.
    assert again.iterations < plain.iterations, (again.iterations, plain.iterations)
    res = h.node.set_parameters(
        [
            Parameter("exact.cone_shift", value=0.05),
            Parameter("exact.weights", value=[1.0, 4.0, 1.0]),
        ]
    )
    assert all(r.successful for r in res), [r.reason for r in res]
    shifted = h.answer(h.probe.send(Q2))
    assert shifted.converged
    F0, F1 = forces_array(plain), forces_array(shifted)
    assert_balances(SEED_POSITIONS, SEED_NORMALS, SEED_FRICTION, F1, Q2)
    assert not np.allclose(F0, F1)
    # The cone shift keeps every force at least 0.05 N "inside" along its normal.
    assert np.all(np.sum(F1 * SEED_NORMALS, axis=1) >= 0.05 - 1e-9)


def test_contacts_that_move_a_little_keep_the_warm_start(solver_harness):
    """A geometry update that moves the same contacts a little keeps the previous dual as
    the warm start (fewer Newton iterations than a cold start on the moved grasp); a
    jump, another contact count or another frame starts cold (as many iterations as a
    cold solve)."""
    import flrs_core

    h = solver_harness(method="optimal", command_timeout=0.0)
    h.probe.geometry_pub.publish(geometry(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, "cup"))
    assert h.spin_until(lambda: h.node.grasp.m == 4)
    q = np.array([0.3, -0.8, 0.2, 0.005, 0.0, 0.01])
    assert h.answer(h.probe.send(q, frame_id="cup")).converged
    rng = np.random.default_rng(4)
    P, N = FOUR_POSITIONS.copy(), FOUR_NORMALS.copy()
    warm_its, cold_its = [], []
    for _ in range(8):  # each step moves every contact 1 % of the size, turns 0.01 rad
        P = P + rng.normal(size=P.shape) * 0.01 * 0.05 / np.sqrt(3)
        N = N + rng.normal(size=N.shape) * 0.01 / np.sqrt(3)
        N = N / np.linalg.norm(N, axis=1, keepdims=True)
        old = h.node.grasp
        h.probe.geometry_pub.publish(geometry(P, N, FOUR_FRICTION, "cup"))
        assert h.spin_until(lambda: h.node.grasp is not old)
        msg = h.answer(h.probe.send(q, frame_id="cup"))
        assert msg.converged
        assert_balances(P, N, FOUR_FRICTION, forces_array(msg), q)
        cold = flrs_core.solve(flrs_core.Grasp(P, N, FOUR_FRICTION), q, method="optimal")
        assert abs(msg.force_norm - cold.force_norm) <= 1e-6 * cold.force_norm
        warm_its.append(msg.iterations)
        cold_its.append(cold.iterations)
    assert sum(warm_its) < sum(cold_its), (warm_its, cold_its)

    # A jump; another frame; another contact count (the first three contacts).
    for P2, N2, mu, frame in (
        (P + 0.2 * 0.05, N, FOUR_FRICTION, "cup"),
        (P, N, FOUR_FRICTION, "other"),
        (P[:3], N[:3], FOUR_FRICTION[:3], "other"),
    ):
        # A command the node rejects first, so that the stream does not re-solve the
        # previous one on the new geometry before q arrives.
        rejected = h.answer(h.probe.send(q, frame_id="nowhere"))
        assert rejected.status == ContactForces.STATUS_INVALID_INPUT
        old = h.node.grasp
        h.probe.geometry_pub.publish(geometry(P2, N2, mu, frame))
        assert h.spin_until(lambda: h.node.grasp is not old)
        msg = h.answer(h.probe.send(q, frame_id=frame))
        cold = flrs_core.solve(flrs_core.Grasp(P2, N2, mu), q, method="optimal")
        assert msg.status == conv.status_code(cold.status)
        assert msg.iterations == cold.iterations, ("not a cold start", frame, len(P2))


def test_default_geometry_parameters_can_change_atomically(solver_harness):
    h = solver_harness(command_timeout=0.0)
    res = h.node.set_parameters_atomically(
        [
            Parameter("geometry.positions", value=[float(x) for x in FOUR_POSITIONS.ravel()]),
            Parameter("geometry.normals", value=[float(x) for x in FOUR_NORMALS.ravel()]),
            Parameter("geometry.friction", value=[float(x) for x in FOUR_FRICTION]),
            Parameter("geometry.engagement", value=[1.0] * 4),
            Parameter("geometry.bidirectional", value=[False] * 4),
            Parameter("geometry.frame_id", value="cup"),
        ]
    )
    assert res.successful, res.reason
    assert h.node.grasp.m == 4
    msg = h.answer(h.probe.send(Q1, frame_id="cup"))
    assert_balances(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, forces_array(msg), Q1)


@pytest.mark.parametrize(
    "param, reason",
    [
        (Parameter("method", value="simplex"), "simplex"),
        (Parameter("flrs.weighting", value="neural"), "neural"),
        (Parameter("flrs.max_iterations", value=-1), ""),
        (Parameter("flrs.analytic_exponent", value=4), "odd"),
        (Parameter("flrs.convergence_offset", value=-1.0), ""),
        (Parameter("command_timeout", value=-2.0), ""),
        (Parameter("publish_rate", value=5.0), "read-only"),
        (Parameter("geometry.positions", value=[1.0, 0.0]), "positions"),
        (Parameter("geometry.friction", value=[0.0]), "friction"),
        (Parameter("exact.weights", value=[-1.0, 2.0, 1.0]), "weights"),
        (Parameter("exact.weights", value=[1.0, 2.0]), "one value per contact"),
    ],
)
def test_invalid_parameter_refused_with_reason(solver_harness, param, reason):
    h = solver_harness(command_timeout=0.0)
    before = h.node.get_parameter(param.name).value
    (res,) = h.node.set_parameters([param])
    assert not res.successful
    assert res.reason and reason.lower() in res.reason.lower()
    assert h.node.get_parameter(param.name).value == before
    assert h.answer(h.probe.send(Q1)).converged


def test_parameter_service_refuses_with_reason(solver_harness):
    """Through the ROS parameter service, as `ros2 param set` would do it."""
    from rcl_interfaces.srv import SetParameters

    h = solver_harness()
    client = h.probe.create_client(SetParameters, "/solver_node/set_parameters")
    assert client.wait_for_service(timeout_sec=WAIT_S)
    req = SetParameters.Request(
        parameters=[
            Parameter("method", value="bogus").to_parameter_msg(),
            Parameter("method", value="flrs").to_parameter_msg(),
        ]
    )
    future = client.call_async(req)
    h.executor.spin_until_future_complete(future, timeout_sec=WAIT_S)
    assert future.done(), "parameter service call timed out"
    bad, good = future.result().results
    assert not bad.successful and "bogus" in bad.reason
    assert good.successful
    assert h.node.get_parameter("method").value == "flrs"


def test_descriptors_have_ranges_and_read_only():
    from flrs_ros.solver_node import PARAMETERS

    _DESCRIPTORS = {p.name: p.descriptor() for p in PARAMETERS}
    assert all(d.description for d in _DESCRIPTORS.values())
    for name in ("publish_rate", "marker_rate", "diagnostics_rate", "command_queue_depth"):
        assert _DESCRIPTORS[name].read_only
    for name in ("publish_rate", "command_timeout", "flrs.convergence_offset"):
        assert _DESCRIPTORS[name].floating_point_range
    for name in ("max_contacts", "flrs.max_iterations"):
        assert _DESCRIPTORS[name].integer_range


def test_config_file_is_found_and_loaded(solver_harness):
    path = find_config("solver_node.yaml")
    assert path is not None and path.name == "solver_node.yaml"
    defaults = packaged_defaults("solver_node")
    assert len(defaults["geometry.positions"]) == 9
    h = solver_harness(cli_args=["--ros-args", "--params-file", str(path)])
    assert h.node.get_parameter("publish_rate").value == defaults["publish_rate"]
    np.testing.assert_allclose(h.node.grasp.positions, SEED_POSITIONS, atol=1e-12)


# --------------------------------------------------------------------------------------
# Markers and diagnostics
# --------------------------------------------------------------------------------------


def test_markers_show_forces_and_cones(solver_harness):
    h = solver_harness(marker_force_scale=0.5, command_timeout=0.0)
    msg = h.answer(h.probe.send(Q1))
    F = forces_array(msg)

    def arrows_match():
        if not h.probe.markers:
            return False
        arrows = [m for m in h.probe.markers[-1].markers if m.ns == "contact_forces"]
        return bool(arrows) and all(m.action == Marker.ADD for m in arrows)

    assert h.spin_until(arrows_match)
    markers = h.probe.markers[-1].markers
    arrows = sorted((m for m in markers if m.ns == "contact_forces"), key=lambda m: m.id)
    cones = sorted((m for m in markers if m.ns == "friction_cones"), key=lambda m: m.id)
    assert [m.id for m in arrows] == [0, 1, 2] and [m.id for m in cones] == [0, 1, 2]
    assert all(m.header.frame_id == "object" for m in markers)
    for i, m in enumerate(arrows):
        assert m.type == Marker.ARROW
        start, end = [np.array([p.x, p.y, p.z]) for p in m.points]
        np.testing.assert_allclose(start, SEED_POSITIONS[i], atol=1e-12)
        np.testing.assert_allclose(end - start, 0.5 * F[i], atol=1e-9)
    for i, m in enumerate(cones):
        assert m.type == Marker.LINE_LIST and len(m.points) % 2 == 0 and m.points
        pts = np.array([[p.x, p.y, p.z] for p in m.points])
        # Every rim point lies on the cone of half-angle atan(mu) about the inward normal.
        rel = pts - SEED_POSITIONS[i]
        axial = rel @ SEED_NORMALS[i]
        radial = np.linalg.norm(rel - axial[:, None] * SEED_NORMALS[i], axis=1)
        rim = axial > 1e-9
        np.testing.assert_allclose(radial[rim], 0.4 * axial[rim], rtol=1e-9)


def test_markers_are_throttled(solver_harness):
    """Every command is answered, but markers come from a timer at marker_rate.

    An upper bound only, over the window the test itself spun for: the marker timer
    fires at most once per period (rcl skips periods it missed), and a busy machine only
    makes the count smaller.
    """
    marker_rate = 5.0
    h = solver_harness(marker_rate=marker_rate, answer_every_command=True, command_timeout=0.0)
    rng = np.random.default_rng(5)
    start, answered = len(h.probe.markers), len(h.probe.forces)
    t0 = time.monotonic()
    # At least 1 s, and at least 50 answered commands, each of which changed the forces.
    while time.monotonic() - t0 < 1.0 or len(h.probe.forces) - answered < 50:
        assert time.monotonic() - t0 < WAIT_S, "commands were not answered"
        h.probe.send(rng.uniform(-1, 1, 6))
        h.executor.spin_once(timeout_sec=0.005)
    elapsed = time.monotonic() - t0
    made = len(h.probe.markers) - start
    # + 2: a marker array made just before the window, and the first tick's
    assert made <= int(elapsed * marker_rate) + 2, (made, elapsed)
    assert h.spin_until(lambda: len(h.probe.markers) > start)  # throttled, not silent


def test_diagnostics_levels_and_values(solver_harness):
    # command_timeout 0 at first: the OK and WARN reports below must not depend on how
    # soon they come after the command (on a busy machine that can be more than 0.5 s).
    h = solver_harness(diagnostics_rate=10.0, command_timeout=0.0)
    first = h.next_diagnostics().status[0]
    # No command yet: an idle hand is fine, not stale.
    assert first.level == DiagnosticStatus.OK and "idle" in first.message, first.message
    ns = h.probe.send(Q1)
    h.answer(ns)
    start = len(h.probe.diagnostics)

    def report_since(start, condition):
        return next((a for a in h.probe.diagnostics[start:] if condition(a)), None)

    def ok(a):
        return a.status[0].level == DiagnosticStatus.OK and int(diag_values(a)["solves"]) >= 1

    assert h.spin_until(lambda: report_since(start, ok) is not None)
    values = diag_values(report_since(start, ok))
    for key in (
        "converged_share",
        "iterations_mean",
        "iterations_max",
        "solve_time_mean_ms",
        "fallbacks",
        "rejected_inputs",
        "command_age_s",
        "geometry_age_s",
        "solver_errors",
    ):
        assert key in values
    start = len(h.probe.diagnostics)
    h.probe.send([float("nan")] * 6)

    def warn(a):
        return (
            a.status[0].level == DiagnosticStatus.WARN and diag_values(a)["rejected_wrench"] == "1"
        )

    assert h.spin_until(lambda: report_since(start, warn) is not None)
    # With a command_timeout the report goes STALE (now, or once the command is 0.2 s old).
    (res,) = h.node.set_parameters([Parameter("command_timeout", value=0.2)])
    assert res.successful, res.reason
    start = len(h.probe.diagnostics)

    def stale(a):
        return a.status[0].level == DiagnosticStatus.STALE

    assert h.spin_until(lambda: report_since(start, stale) is not None)
    assert float(diag_values(report_since(start, stale))["command_age_s"]) > 0.2


# --------------------------------------------------------------------------------------
# Conversions (pure functions; no executor needed)
# --------------------------------------------------------------------------------------


def test_status_mapping_covers_every_core_status():
    import flrs_core

    assert conv.status_code(flrs_core.Status.CONVERGED) == ContactForces.STATUS_CONVERGED
    assert conv.status_code(flrs_core.Status.NOT_CONVERGED) == ContactForces.STATUS_NOT_CONVERGED
    assert conv.status_code(flrs_core.Status.INFEASIBLE) == ContactForces.STATUS_INFEASIBLE
    assert conv.status_code(flrs_core.Status.FAILED) == ContactForces.STATUS_SOLVER_ERROR
    assert conv.status_code("converged") == ContactForces.STATUS_CONVERGED
    assert conv.status_name(ContactForces.STATUS_STALE_COMMAND) == "stale_command"


def test_geometry_round_trip():
    import flrs_core

    g = flrs_core.Grasp(
        FOUR_POSITIONS,
        FOUR_NORMALS,
        FOUR_FRICTION,
        engagement=[1, 0.5, 1, 1],
        bidirectional=[False, False, True, False],
    )
    back = conv.geometry_to_grasp(conv.grasp_to_geometry(g, "cup"))
    for name in ("positions", "normals", "friction", "engagement", "bidirectional"):
        np.testing.assert_array_equal(getattr(back, name), getattr(g, name))


def test_wrench_round_trip_and_check():
    q = np.arange(1.0, 7.0)
    np.testing.assert_array_equal(conv.wrench_to_array(conv.array_to_wrench(q)), q)
    w = conv.array_to_wrench(q)
    w.torque.y = float("nan")
    with pytest.raises(conv.ConversionError, match="torque.y"):
        conv.wrench_to_array(w)


# --------------------------------------------------------------------------------------
# Honest streams: reasons per kind, no NaN, floats only
# --------------------------------------------------------------------------------------


def test_a_bad_geometry_right_after_a_bad_wrench_is_warned_too(solver_harness, capfd):
    """The warning throttle is per kind of input: one kind's warning does not silence
    another's."""
    h = solver_harness(command_timeout=0.0, diagnostics_rate=5.0)
    warnings_in(capfd, "")
    t0 = time.monotonic()
    h.probe.send([float("nan")] * 6)
    h.probe.geometry_pub.publish(_seed_with(friction=0.0))
    assert h.spin_until(lambda: h.node.rejected["wrench"] == 1 and h.node.rejected["geometry"] == 1)
    if time.monotonic() - t0 >= THROTTLE_S:
        pytest.skip("the machine stalled for longer than the throttle interval")
    lines = warnings_in(capfd, "rejected")
    assert any("rejected wrench" in w and "finite" in w for w in lines), lines
    assert any("rejected geometry" in w and "friction" in w for w in lines), lines
    values = diag_values(h.next_diagnostics())
    assert "finite" in values["last_rejected_wrench"]
    assert "friction" in values["last_rejected_geometry"]
    assert values["last_rejected_request"] == "" and values["last_rejected_parameter"] == ""


def test_field_checks_are_on_in_these_tests():
    """The node tests run with ROS_PYTHON_CHECK_FIELDS=1 (conftest): an int put into a
    float64 field raises here instead of going out as 5e-324."""
    with pytest.raises(AssertionError):
        Point(x=1)
    with pytest.raises(AssertionError):
        Contact().engagement = 1


def test_non_finite_solver_output_is_never_published(solver_harness, monkeypatch):
    import flrs_core

    h = solver_harness(command_timeout=0.0, method="flrs", diagnostics_rate=5.0)
    real = flrs_core.Solver.solve

    def nan_forces(solver, wrench):
        result = real(solver, wrench)
        return result._replace(
            forces=np.full_like(result.forces, np.nan), status=flrs_core.Status.NOT_CONVERGED
        )

    monkeypatch.setattr(flrs_core.Solver, "solve", nan_forces)  # the node's Solvers
    msg = h.answer(h.probe.send(Q1))
    assert msg.status == ContactForces.STATUS_SOLVER_ERROR and len(msg.forces) == 0
    assert "non-finite" in msg.message
    res = h.call(SolveGrasp.Request(wrench=conv.array_to_wrench(Q2)))
    assert not res.success and len(res.result.forces) == 0
    assert int(diag_values(h.next_diagnostics())["solver_errors"]) >= 1
    monkeypatch.undo()
    assert h.answer(h.probe.send(Q2)).converged
    # (the fixture checks every published float of the test for NaN and inf)


def test_bidirectional_margin_is_the_largest_float_not_inf():
    import flrs_core

    grasp = flrs_core.Grasp(
        SEED_POSITIONS, SEED_NORMALS, SEED_FRICTION, bidirectional=[True, False, False]
    )
    result = flrs_core.solve(grasp, Q1, method="optimal")
    msg = conv.result_to_forces(result, stamp=conv.ns_to_time(1), frame_id="object")
    assert msg.friction_margin[0] == conv.FLOAT_MAX
    assert all(math.isfinite(x) for x in msg.friction_margin)


# --------------------------------------------------------------------------------------
# command_timeout from header.stamp
# --------------------------------------------------------------------------------------


def test_a_command_stamped_long_ago_is_stale_on_arrival(solver_harness):
    """Timed from its stamp: a command that spent longer than command_timeout on its way
    is never answered CONVERGED."""
    h = solver_harness(command_timeout=0.5)
    now = h.node.get_clock().now().nanoseconds
    old = h.probe.send(Q1, stamp=now - 2_000_000_000)
    answer = h.answer(old)
    assert answer.status == ContactForces.STATUS_STALE_COMMAND, answer
    assert "stamped" in answer.message
    assert not any(m.converged for m in h.probe.answers_to(old))


def _answers_to_zero_stamp(h):
    return [m for m in h.probe.answers_to(0) if m.status != ContactForces.STATUS_NO_COMMAND]


def test_a_zero_stamp_is_timed_from_receipt(solver_harness):
    h = solver_harness(command_timeout=30.0, diagnostics_rate=5.0)
    h.probe.send(Q1, stamp=0)
    assert h.spin_until(lambda: _answers_to_zero_stamp(h))
    assert _answers_to_zero_stamp(h)[0].converged  # not 1.7e9 s old
    values = diag_values(h.next_diagnostics())
    assert values["command_age_from"] == "receipt" and values["commands_with_zero_stamp"] == "1"


@pytest.mark.parametrize(
    "offset_s, key",
    [
        (1000.0, "commands_stamped_in_future"),  # a sender clock far ahead
        (-1.7e9, "commands_stamped_by_another_clock"),  # sim time against system time
    ],
)
def test_a_stamp_from_a_clock_that_disagrees_is_timed_from_receipt(solver_harness, offset_s, key):
    h = solver_harness(command_timeout=0.5, diagnostics_rate=5.0)
    now = h.node.get_clock().now().nanoseconds
    ns = h.probe.send(Q1, stamp=now + int(offset_s * 1e9))
    answer = h.answer(ns)
    assert answer.converged, answer  # not stale at once (past), nor for 1000 s (future)
    # ... and it does go stale, command_timeout after its receipt.
    assert h.spin_until(
        lambda: h.probe.answers_to(ns)[-1].status == ContactForces.STATUS_STALE_COMMAND
    )
    values = diag_values(h.next_diagnostics())
    assert values[key] == "1" and "receipt" in values["clock_note"], values


# --------------------------------------------------------------------------------------
# QoS overrides, namespaces, diagnostics names
# --------------------------------------------------------------------------------------


def test_qos_overrides_match_a_best_effort_teleop(solver_harness):
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    h = solver_harness(
        command_timeout=0.0,
        **{
            "qos_overrides./wrench.subscription.reliability": "best_effort",
            "qos_overrides./contact_forces.publisher.depth": 7,
            "qos_overrides./contact_geometry.subscription.depth": 3,
        },
    )
    assert h.node._wrench_sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert h.node._forces_pub.qos_profile.depth == 7
    assert h.node._geometry_sub.qos_profile.depth == 3
    teleop = h.probe.create_publisher(
        WrenchStamped, "wrench", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    )
    assert h.spin_until(lambda: teleop.get_subscription_count() > 0)
    msg = WrenchStamped()
    msg.header.stamp = h.node.get_clock().now().to_msg()
    msg.wrench = conv.array_to_wrench(Q1)
    ns = stamp_ns(msg.header.stamp)
    # Best effort: a sample may be lost; send again until answered.
    assert h.spin_until(lambda: h.probe.answers_to(ns) or teleop.publish(msg))
    assert h.probe.answers_to(ns)[0].converged


def test_qos_overrides_are_read_only(solver_harness):
    h = solver_harness()
    (res,) = h.node.set_parameters(
        [Parameter("qos_overrides./wrench.subscription.reliability", value="best_effort")]
    )
    assert not res.successful


def test_two_hands_in_two_namespaces_from_one_params_file(ros_context, tmp_path):
    """The README's example: one file keyed /** serves both hands; diagnostics names
    tell them apart."""
    from conftest import Harness, Probe
    from rclpy.executors import SingleThreadedExecutor

    from flrs_ros.solver_node import SolverNode

    params = tmp_path / "hands.yaml"
    params.write_text(
        "/**:\n  ros__parameters:\n    method: optimal\n"
        "    command_timeout: 0.0\n    diagnostics_rate: 5.0\n"
    )
    executor = SingleThreadedExecutor(context=ros_context)
    hands = {}
    try:
        for ns in ("left_hand", "right_hand"):
            node = SolverNode(
                context=ros_context,
                namespace=ns,
                cli_args=["--ros-args", "--params-file", str(params)],
            )
            probe = Probe(ros_context, namespace=ns)
            executor.add_node(node)
            executor.add_node(probe)
            hands[ns] = Harness(ros_context, executor, node, probe)
        for h in hands.values():
            assert h.node.get_parameter("method").value == "optimal"
            h.wait_connected()
        left = hands["left_hand"].answer(hands["left_hand"].probe.send(Q1))
        assert left.converged and left.method == "optimal"
        assert not hands["right_hand"].probe.answers_to(stamp_ns(left.command_stamp))
        names = set()
        for ns, h in hands.items():
            report = h.next_diagnostics()
            mine = [
                s
                for s in (a.status[0] for a in h.probe.diagnostics)
                if s.name.startswith(f"/{ns}/solver_node")
            ]
            assert mine, [a.status[0].name for a in h.probe.diagnostics]
            names.add(mine[0].name)
            assert report is not None
        assert len(names) == 2
    finally:
        executor.shutdown()
        for h in hands.values():
            h.probe.destroy_node()
            h.node.destroy_node()

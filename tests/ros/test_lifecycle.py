"""solver_node as a managed lifecycle node, driven from another node.

A "manager" node calls the standard lifecycle services of the solver
(``<node>/change_state``, ``<node>/get_state``), as nav2's lifecycle manager or
``ros2 lifecycle set`` would; a probe node plays the rest of the robot.  One Context and
one executor per test, no launch.  Waits are conditions with busy-machine deadlines.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import WAIT_S, Harness, Probe, diag_values, stamp_ns
from diagnostic_msgs.msg import DiagnosticStatus
from flrs_interfaces.msg import ContactForces
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from test_solver_node import FOUR_FRICTION, FOUR_NORMALS, FOUR_POSITIONS, geometry

pytestmark = pytest.mark.timeout(4 * WAIT_S)

Q1 = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
Q2 = np.array([0.3, -0.8, 0.2, 0.05, 0.0, 0.1])


class Manager(Node):
    """A lifecycle manager: clients of the solver's change_state and get_state."""

    def __init__(self, context, target: str):
        super().__init__("lifecycle_manager", context=context)
        self.change = self.create_client(ChangeState, f"{target}/change_state")
        self.get = self.create_client(GetState, f"{target}/get_state")


class LifecycleHarness(Harness):
    def __init__(self, context, executor, node, probe, manager):
        super().__init__(context, executor, node, probe)
        self.manager = manager

    def _call(self, client, request):
        assert self.spin_until(client.service_is_ready), f"{client.srv_name} not available"
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=WAIT_S)
        assert future.done(), f"{client.srv_name} did not answer"
        return future.result()

    def transition(self, transition_id: int) -> bool:
        request = ChangeState.Request()
        request.transition.id = transition_id
        return self._call(self.manager.change, request).success

    def state(self) -> str:
        return self._call(self.manager.get, GetState.Request()).current_state.label

    def graph(self) -> tuple:
        """(contact_forces publishers, wrench subscribers, solve services) on the graph."""
        p = self.probe
        return (
            p.count_publishers("contact_forces"),
            p.count_subscribers("wrench"),
            p.count_services("solve"),
        )

    def taken(self, ns: int) -> bool:
        """Has the node taken the command stamped ``ns`` (active or not)?"""
        cmd = self.node._command
        return cmd is not None and stamp_ns(cmd.stamp) == ns

    def quiet_for_reports(self, reports: int = 2) -> None:
        """Wait for ``reports`` diagnostics reports made from now on: an active stream
        (100 Hz) would publish dozens of contact_forces meanwhile."""
        for _ in range(reports):
            self.next_diagnostics()


@pytest.fixture
def managed(ros_context):
    """Factory: ``managed(**parameters)`` -> LifecycleHarness with a SolverNode that was
    built with autostart false (unconfigured) unless the parameters say otherwise."""
    from flrs_ros.solver_node import SolverNode

    made = []

    def make(namespace: str = "", **parameters):
        parameters.setdefault("autostart", False)
        overrides = [
            Parameter(name.replace("__", "."), value=value) for name, value in parameters.items()
        ]
        node = SolverNode(context=ros_context, namespace=namespace, parameter_overrides=overrides)
        probe = Probe(ros_context, namespace=namespace)
        manager = Manager(ros_context, node.get_fully_qualified_name())
        executor = SingleThreadedExecutor(context=ros_context)
        for n in (node, probe, manager):
            executor.add_node(n)
        h = LifecycleHarness(ros_context, executor, node, probe, manager)
        made.append(h)
        return h

    yield make
    for h in made:
        h.executor.shutdown()
        h.manager.destroy_node()
        h.probe.destroy_node()
        h.node.destroy_node()


def test_autostart_false_waits_unconfigured_with_nothing_on_the_graph(managed):
    h = managed()
    assert h.state() == "unconfigured"
    assert h.graph() == (0, 0, 0)
    assert h.node.grasp is None  # nothing built yet


def test_configure_then_activate_through_the_services(managed):
    h = managed(command_timeout=0.0, diagnostics_rate=5.0)
    assert h.transition(Transition.TRANSITION_CONFIGURE)
    assert h.state() == "inactive"
    assert h.node.grasp is not None and h.node.grasp.m == 3
    assert h.spin_until(lambda: h.graph() == (1, 1, 1)), h.graph()
    h.wait_connected()

    # Inactive: the command is taken (and checked) but not answered.
    early = h.probe.send(Q1)
    assert h.spin_until(lambda: h.taken(early))
    h.quiet_for_reports()
    assert h.probe.forces == []
    report = h.next_diagnostics().status[0]
    assert report.level == DiagnosticStatus.OK, report.message
    assert diag_values(h.next_diagnostics())["lifecycle_state"] == "inactive"
    res = h.call(_solve_request(Q1))
    assert not res.success and "not active" in res.message, res.message
    # A clear answer, also for a client that reads only the result's status.
    assert res.result.status == ContactForces.STATUS_INVALID_INPUT, res.result.status
    assert not res.result.converged and len(res.result.forces) == 0
    assert "inactive" in res.result.message, res.result.message

    assert h.transition(Transition.TRANSITION_ACTIVATE)
    assert h.state() == "active"
    # The command taken while inactive is answered by the stream once active ...
    assert h.answer(early).converged
    # ... and every new one as it arrives.
    assert h.answer(h.probe.send(Q2)).converged
    assert h.call(_solve_request(Q1)).success


def _solve_request(q):
    from flrs_interfaces.srv import SolveGrasp

    from flrs_ros import conversions as conv

    req = SolveGrasp.Request()
    req.wrench = conv.array_to_wrench(q)
    return req


def test_deactivated_node_publishes_no_forces_and_keeps_its_state(managed):
    h = managed(autostart=True, command_timeout=0.0, diagnostics_rate=5.0)
    assert h.state() == "active"
    h.wait_connected()
    h.probe.geometry_pub.publish(geometry(FOUR_POSITIONS, FOUR_NORMALS, FOUR_FRICTION, "cup"))
    assert h.spin_until(lambda: h.node.grasp.m == 4)
    first = h.answer(h.probe.send(Q1, frame_id="cup"))
    assert first.converged and len(first.forces) == 4
    grasp = h.node.grasp

    assert h.transition(Transition.TRANSITION_DEACTIVATE)
    off_ns = h.node.get_clock().now().nanoseconds  # the transition has run by now
    assert h.state() == "inactive"
    during = h.probe.send(Q2, frame_id="cup")
    assert h.spin_until(lambda: h.taken(during))
    h.quiet_for_reports(3)
    # Every message is stamped when published: none may be stamped after the transition
    # (what was published before it may still be arriving; that is not checked).
    late = [
        (m.status, stamp_ns(m.command_stamp))
        for m in h.probe.forces
        if stamp_ns(m.header.stamp) >= off_ns
    ]
    assert late == []
    assert not h.probe.answers_to(during)
    assert h.node.grasp is grasp  # the geometry received on the topic is kept

    assert h.transition(Transition.TRANSITION_ACTIVATE)
    # Reactivated: the latest command (sent while inactive) and the next one are
    # answered, with the geometry from before.
    assert h.answer(during).converged
    after = h.answer(h.probe.send(Q1, frame_id="cup"))
    assert after.converged and len(after.forces) == 4 and after.header.frame_id == "cup"


def test_cleanup_releases_everything_and_configure_builds_it_again(managed):
    h = managed(autostart=True, command_timeout=0.0)
    h.wait_connected()
    assert h.answer(h.probe.send(Q1)).converged
    assert h.transition(Transition.TRANSITION_DEACTIVATE)
    assert h.transition(Transition.TRANSITION_CLEANUP)
    assert h.state() == "unconfigured"
    assert h.spin_until(lambda: h.graph() == (0, 0, 0)), h.graph()
    assert h.node.grasp is None and h.node._command is None
    # Parameters can be changed while unconfigured and are used by the next configure.
    h.node.set_parameters([Parameter("method", value="optimal")])
    assert h.transition(Transition.TRANSITION_CONFIGURE)
    assert h.transition(Transition.TRANSITION_ACTIVATE)
    h.wait_connected()
    answer = h.answer(h.probe.send(Q2))
    assert answer.converged and answer.method == "optimal"


def test_shutdown_from_active_finalizes_and_releases(managed):
    h = managed(autostart=True)
    h.wait_connected()
    assert h.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert h.state() == "finalized"
    assert h.spin_until(lambda: h.graph() == (0, 0, 0)), h.graph()
    assert h.node._timers == [] and h.node._entities == []


def test_configure_fails_on_invalid_parameters_and_stays_unconfigured(managed, capfd):
    h = managed(method="bogus")
    assert not h.transition(Transition.TRANSITION_CONFIGURE)
    assert h.state() == "unconfigured"
    assert h.graph() == (0, 0, 0)
    out, err = capfd.readouterr()
    assert "configure failed" in out + err and "bogus" in out + err
    # Fixed, it configures.
    h.node.set_parameters([Parameter("method", value="flrs")])
    assert h.transition(Transition.TRANSITION_CONFIGURE)
    assert h.state() == "inactive"


def test_autostart_with_invalid_parameters_raises_as_before(ros_context):
    from flrs_ros.solver_node import SolverNode

    with pytest.raises(ValueError, match="bogus"):
        SolverNode(context=ros_context, parameter_overrides=[Parameter("method", value="bogus")])


def test_transitions_are_refused_where_the_state_machine_has_none(managed):
    h = managed()
    assert not h.transition(Transition.TRANSITION_ACTIVATE)  # unconfigured: no activate
    assert h.state() == "unconfigured"
    assert h.transition(Transition.TRANSITION_CONFIGURE)
    assert not h.transition(Transition.TRANSITION_CONFIGURE)  # inactive: no configure
    assert h.state() == "inactive"


def test_no_forces_message_while_inactive_even_from_the_stream_timer(managed):
    """A node configured and never activated: a stream of commands, no answer at all."""
    h = managed(command_timeout=0.0, publish_rate=200.0, diagnostics_rate=5.0)
    assert h.transition(Transition.TRANSITION_CONFIGURE)
    h.wait_connected()
    stamps = [h.probe.send(Q1 * (k + 1)) for k in range(20)]
    assert h.spin_until(lambda: h.taken(stamps[-1]))
    h.quiet_for_reports(3)
    assert h.probe.forces == []


def _arrows(array) -> list:
    from visualization_msgs.msg import Marker

    return [m for m in array.markers if m.ns == "contact_forces" and m.action == Marker.ADD]


def _deletes_all(array) -> bool:
    from visualization_msgs.msg import Marker

    return any(m.action == Marker.DELETEALL for m in array.markers)


def test_deactivate_clears_the_latched_markers(managed, ros_context):
    """contact_markers is latched: after deactivate a viewer, and one that subscribes
    only then, must not keep showing the forces of a node that no longer answers."""
    from conftest import LATCHED
    from visualization_msgs.msg import MarkerArray

    h = managed(autostart=True, command_timeout=0.0, marker_rate=20.0)
    h.wait_connected()
    assert h.answer(h.probe.send(Q1)).converged
    assert h.spin_until(lambda: h.probe.markers and _arrows(h.probe.markers[-1]))

    assert h.transition(Transition.TRANSITION_DEACTIVATE)
    assert h.spin_until(lambda: _deletes_all(h.probe.markers[-1])), h.probe.markers[-1]
    late = []
    viewer = Node("late_viewer", context=ros_context)
    viewer.create_subscription(MarkerArray, "contact_markers", late.append, LATCHED)
    h.executor.add_node(viewer)
    try:
        assert h.spin_until(lambda: late), "the latched sample never arrived"
        assert _deletes_all(late[-1]) and not _arrows(late[-1]), late[-1]
        # Reactivated, the forces are drawn again.
        assert h.transition(Transition.TRANSITION_ACTIVATE)
        assert h.spin_until(lambda: _arrows(late[-1]))
    finally:
        h.executor.remove_node(viewer)
        viewer.destroy_node()


def test_shutdown_from_active_clears_the_markers(managed):
    h = managed(autostart=True, command_timeout=0.0, marker_rate=20.0)
    h.wait_connected()
    assert h.answer(h.probe.send(Q1)).converged
    assert h.spin_until(lambda: h.probe.markers and _arrows(h.probe.markers[-1]))
    assert h.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert h.spin_until(lambda: _deletes_all(h.probe.markers[-1])), h.probe.markers[-1]


def test_transition_event_reports_each_transition(managed):
    """The README names ``<node>/transition_event``: a lifecycle manager or monitor sees
    every transition there, the intermediate states included."""
    from lifecycle_msgs.msg import State, TransitionEvent

    h = managed(command_timeout=0.0)
    events = []
    h.manager.create_subscription(
        TransitionEvent, f"{h.node.get_fully_qualified_name()}/transition_event", events.append, 10
    )
    assert h.spin_until(
        lambda: (
            h.manager.count_publishers(f"{h.node.get_fully_qualified_name()}/transition_event") > 0
        )
    )

    def seen(count):
        assert h.spin_until(lambda: len(events) >= count), [
            (e.start_state.label, e.goal_state.label) for e in events
        ]
        return [(e.start_state.id, e.goal_state.id) for e in events[:count]]

    assert h.transition(Transition.TRANSITION_CONFIGURE)
    assert h.transition(Transition.TRANSITION_ACTIVATE)
    assert h.transition(Transition.TRANSITION_DEACTIVATE)
    assert seen(6) == [
        (State.PRIMARY_STATE_UNCONFIGURED, State.TRANSITION_STATE_CONFIGURING),
        (State.TRANSITION_STATE_CONFIGURING, State.PRIMARY_STATE_INACTIVE),
        (State.PRIMARY_STATE_INACTIVE, State.TRANSITION_STATE_ACTIVATING),
        (State.TRANSITION_STATE_ACTIVATING, State.PRIMARY_STATE_ACTIVE),
        (State.PRIMARY_STATE_ACTIVE, State.TRANSITION_STATE_DEACTIVATING),
        (State.TRANSITION_STATE_DEACTIVATING, State.PRIMARY_STATE_INACTIVE),
    ]
    # (The events' own ``transition`` field arrives empty, id 0, from rcl_lifecycle of
    # the Kilted wheels: the start and goal states are what a monitor can rely on.)
    # Cleanup too (a manager that restarts a node waits for this one).
    assert h.transition(Transition.TRANSITION_CLEANUP)
    assert seen(8)[-2:] == [
        (State.PRIMARY_STATE_INACTIVE, State.TRANSITION_STATE_CLEANINGUP),
        (State.TRANSITION_STATE_CLEANINGUP, State.PRIMARY_STATE_UNCONFIGURED),
    ]

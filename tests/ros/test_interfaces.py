"""The generated flrs_interfaces types work through rclpy in one process.

No launch, no second process: a fresh rclpy Context per test, a node and a
SingleThreadedExecutor.  The test runner sets the DDS environment
(ROS_AUTOMATIC_DISCOVERY_RANGE=OFF or LOCALHOST, a random ROS_DOMAIN_ID,
ROS_LOG_DIR); this module does not touch it.
"""

import math
import time

import pytest

rclpy = pytest.importorskip("rclpy")
flrs_msg = pytest.importorskip("flrs_interfaces.msg")
flrs_srv = pytest.importorskip("flrs_interfaces.srv")

from geometry_msgs.msg import Point, Vector3, Wrench  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

Contact = flrs_msg.Contact
ContactForces = flrs_msg.ContactForces
ContactGeometry = flrs_msg.ContactGeometry
SolveGrasp = flrs_srv.SolveGrasp

#: Deadline [s] of a wait (a message, a reply): for hangs, sized for a busy machine.
TIMEOUT_S = 60.0

STATUS_NAMES = (
    "STATUS_UNSET",
    "STATUS_CONVERGED",
    "STATUS_NOT_CONVERGED",
    "STATUS_INFEASIBLE",
    "STATUS_INVALID_INPUT",
    "STATUS_NO_GEOMETRY",
    "STATUS_NO_COMMAND",
    "STATUS_STALE_COMMAND",
    "STATUS_SOLVER_ERROR",
)


@pytest.fixture
def ros():
    """(node, executor) on a fresh Context, destroyed after the test."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("test_flrs_interfaces", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def spin_until(executor, predicate, timeout_s=TIMEOUT_S):
    """Spin until predicate() is true; return whether it became true in time."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True


def make_contact(i, **overrides):
    return Contact(
        position=Point(x=0.1 * i, y=-0.02 * i, z=0.03),
        normal=Vector3(x=-1.0, y=0.5 * i, z=0.0),
        friction=0.3 + 0.1 * i,
        **overrides,
    )


def make_geometry():
    geometry = ContactGeometry()
    geometry.header.frame_id = "object"
    geometry.header.stamp.sec = 12
    geometry.header.stamp.nanosec = 345
    geometry.contacts = [
        make_contact(0),
        make_contact(1, engagement=0.25),
        make_contact(2, bidirectional=True),
    ]
    return geometry


def test_contact_defaults():
    contact = Contact()
    assert contact.engagement == 1.0
    assert contact.friction == 0.0
    assert contact.bidirectional is False


def test_status_constants_exist_and_are_distinct():
    values = [getattr(ContactForces, name) for name in STATUS_NAMES]
    assert values == list(range(len(STATUS_NAMES)))
    assert len(set(values)) == len(values)
    assert ContactForces().status == ContactForces.STATUS_UNSET


def test_contact_geometry_round_trip(ros):
    node, executor = ros
    qos = QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    received = []
    node.create_subscription(ContactGeometry, "contact_geometry", received.append, qos)
    publisher = node.create_publisher(ContactGeometry, "contact_geometry", qos)
    assert spin_until(executor, lambda: publisher.get_subscription_count() > 0)

    sent = make_geometry()
    publisher.publish(sent)
    assert spin_until(executor, lambda: received), "no ContactGeometry received"

    got = received[0]
    assert got == sent
    assert got.header.frame_id == "object"
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (12, 345)
    assert len(got.contacts) == 3
    for i, contact in enumerate(got.contacts):
        assert (contact.position.x, contact.position.y, contact.position.z) == (
            0.1 * i,
            -0.02 * i,
            0.03,
        )
        assert (contact.normal.x, contact.normal.y, contact.normal.z) == (-1.0, 0.5 * i, 0.0)
        assert contact.friction == 0.3 + 0.1 * i
    assert [c.engagement for c in got.contacts] == [1.0, 0.25, 1.0]
    assert [c.bidirectional for c in got.contacts] == [False, False, True]


def test_solve_grasp_service_round_trip(ros):
    node, executor = ros
    requests = []

    def solve(request, response):
        requests.append(request)
        n = len(request.geometry.contacts)
        result = response.result
        result.header.frame_id = request.geometry.header.frame_id
        result.forces = [Vector3(x=request.wrench.force.x / n, y=0.0, z=0.0) for _ in range(n)]
        result.friction_margin = [
            math.inf if c.bidirectional else c.friction for c in request.geometry.contacts
        ]
        result.status = ContactForces.STATUS_CONVERGED
        result.converged = True
        result.method = request.method or "flrs"
        result.iterations = 7
        result.message = "toy"
        response.success = result.status == ContactForces.STATUS_CONVERGED
        response.message = result.message
        return response

    node.create_service(SolveGrasp, "solve_grasp", solve)
    client = node.create_client(SolveGrasp, "solve_grasp")
    assert spin_until(executor, client.service_is_ready), "service not available"

    request = SolveGrasp.Request(
        wrench=Wrench(force=Vector3(x=3.0, y=0.0, z=-9.81)),
        geometry=make_geometry(),
        method="optimal",
    )
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=TIMEOUT_S)
    assert future.done(), "no SolveGrasp response"

    response = future.result()
    assert len(requests) == 1
    assert requests[0].wrench.force.z == -9.81
    assert requests[0].geometry == request.geometry
    assert response.success is True
    assert response.message == "toy"
    result = response.result
    assert result.status == ContactForces.STATUS_CONVERGED
    assert result.converged is True
    assert result.method == "optimal"
    assert result.iterations == 7
    assert result.header.frame_id == "object"
    assert [f.x for f in result.forces] == [1.0, 1.0, 1.0]
    assert list(result.friction_margin[:2]) == pytest.approx([0.3, 0.4])
    assert math.isinf(result.friction_margin[2])
    node.destroy_client(client)

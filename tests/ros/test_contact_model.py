"""The contact model of issue 14 through the ROS layer: Contact names, normal force
bounds, soft fingers (torsional friction), torques, capacity and the geometry stamp.

Conversions without a node first (round trips, every bad value refused naming the
contact), then solver_node in process (service, topics, parameters, markers).  The
mechanics are checked independently (plain numpy: the net wrench with the contacts'
moments tau_i n_i, the bounds, |tau_i| <= gamma_i f_n,i), and the capacity against a
grasp whose capacity is known in closed form.
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from conftest import WAIT_S, forces_array, stamp_ns
from flrs_interfaces.msg import Contact, ContactForces, ContactGeometry
from flrs_interfaces.srv import SolveGrasp
from geometry_msgs.msg import Point, Vector3
from rclpy.parameter import Parameter
from std_msgs.msg import Header
from visualization_msgs.msg import Marker

import flrs_core
from flrs_ros import conversions as conv
from flrs_ros import markers as mk
from flrs_ros.params import packaged_defaults

pytestmark = pytest.mark.timeout(3 * WAIT_S)

INF = float("inf")

# Two soft fingers pinching along x (the object's x axis through both contacts).  A
# moment about x can only come from their torsion: -tau_0 + tau_1 = M_x, with
# |tau_i| <= gamma f_n,i.  So point contacts cannot hold it at all, and with ceilings
# f_n <= F_MAX the largest M_x is 2 gamma F_MAX: the capacity along (0, 0, 0, M, 0, 0) is
# 2 gamma F_MAX / M, exactly.
PINCH_P = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
PINCH_N = -PINCH_P
PINCH_MU = 0.5
GAMMA = 0.02  # [m]
F_MAX = 1.0  # [N]
M_X = 0.01  # [N m]
Q_TWIST = np.array([0.0, 0.0, 0.0, M_X, 0.0, 0.0])
TWIST_CAPACITY = 2 * GAMMA * F_MAX / M_X  # 4.0

SEED_P = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])
SEED_N = -SEED_P
NAMES = ("thumb", "index", "middle")


def contact(p, n, mu=0.4, **fields) -> Contact:
    return Contact(
        position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
        normal=Vector3(x=float(n[0]), y=float(n[1]), z=float(n[2])),
        friction=float(mu),
        **fields,
    )


def seed_geometry(frame_id="object", stamp_ns_=0, **per_contact) -> ContactGeometry:
    """The seed's three-contact sphere; ``per_contact[field]`` is a list of 3 values."""
    msg = ContactGeometry()
    msg.header.frame_id = frame_id
    msg.header.stamp = conv.ns_to_time(stamp_ns_)
    msg.contacts = [
        contact(p, n, **{k: v[i] for k, v in per_contact.items()})
        for i, (p, n) in enumerate(zip(SEED_P, SEED_N))
    ]
    return msg


def pinch_geometry(max_normal_force=F_MAX, gamma=GAMMA, stamp=0, **extra) -> ContactGeometry:
    msg = ContactGeometry()
    msg.header.frame_id = "object"
    msg.header.stamp = conv.ns_to_time(stamp)
    msg.contacts = [
        contact(
            p,
            n,
            PINCH_MU,
            name=name,
            max_normal_force=float(max_normal_force),
            torsional_friction=float(gamma),
            **extra,
        )
        for p, n, name in zip(PINCH_P, PINCH_N, ("left", "right"))
    ]
    return msg


def pinch_parameters(**overrides) -> dict:
    """solver_harness parameters making the pinch the node's default geometry."""
    params = {
        "command_timeout": 0.0,
        "method": "auto",
        "geometry__positions": [float(x) for x in PINCH_P.ravel()],
        "geometry__normals": [float(x) for x in PINCH_N.ravel()],
        "geometry__friction": [PINCH_MU],
        "geometry__engagement": [1.0, 1.0],
        "geometry__bidirectional": [False, False],
        "geometry__names": ["left", "right"],
        "geometry__max_normal_force": [F_MAX],
        "geometry__torsional_friction": [GAMMA],
    }
    params.update(overrides)
    return params


def check_model(positions, normals, friction, lo, hi, gamma, forces, torques, q, tol=1e-7):
    """Independently: W F + sum tau_i n_i = Q, friction cones, bounds, torsion limits."""
    p = np.asarray(positions, float)
    n = np.asarray(normals, float)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    f = np.asarray(forces, float)
    tau = np.asarray(torques, float)
    scale = max(np.linalg.norm(q), np.linalg.norm(f), 1e-12)
    net = np.concatenate([f.sum(axis=0), np.cross(p, f).sum(axis=0) + (tau[:, None] * n).sum(0)])
    np.testing.assert_allclose(net, q, atol=tol * scale)
    fn = np.sum(f * n, axis=1)
    ft = np.linalg.norm(f - fn[:, None] * n, axis=1)
    assert np.all(ft <= np.asarray(friction) * fn + tol * scale), (ft, fn)
    assert np.all(fn >= np.asarray(lo) - tol * scale), (fn, lo)
    assert np.all(fn <= np.asarray(hi) + tol * scale), (fn, hi)
    assert np.all(np.abs(tau) <= np.asarray(gamma) * fn + tol * scale), (tau, fn)
    return fn


# --------------------------------------------------------------------------------------
# Conversions: every new field there and back
# --------------------------------------------------------------------------------------


def test_new_fields_default_to_todays_model():
    c = Contact()
    assert (c.name, c.min_normal_force, c.max_normal_force, c.torsional_friction) == (
        "",
        0.0,
        0.0,
        0.0,
    )
    g = conv.geometry_to_grasp(seed_geometry())
    assert not g.has_force_bounds and not g.has_soft_contacts
    assert np.all(g.max_normal_force == INF) and np.all(g.min_normal_force == 0.0)
    assert g.names == ("", "", "") and isinstance(g, flrs_core.Grasp)
    out = ContactForces()
    assert out.capacity == ContactForces.CAPACITY_NOT_COMPUTED == -1.0
    assert list(out.names) == [] and list(out.torques) == []


@pytest.mark.parametrize("no_ceiling", [0.0, INF])
def test_round_trip_of_every_new_field(no_ceiling):
    msg = seed_geometry(
        stamp_ns_=1_234_567_891,
        name=list(NAMES),
        min_normal_force=[0.5, 0.0, 0.25],
        max_normal_force=[4.0, no_ceiling, 2.0],
        torsional_friction=[0.01, 0.0, 0.003],
    )
    g = conv.geometry_to_grasp(msg)
    assert g.names == NAMES and g.stamp_ns == 1_234_567_891
    assert g.min_normal_force.tolist() == [0.5, 0.0, 0.25]
    assert g.max_normal_force.tolist() == [4.0, INF, 2.0]  # both spellings: no ceiling
    assert g.torsional_friction.tolist() == [0.01, 0.0, 0.003]
    back = conv.grasp_to_geometry(g, "object", stamp=msg.header.stamp)
    assert [c.name for c in back.contacts] == list(NAMES)
    # No ceiling goes out as 0 (messages hold no inf) and comes back as inf.
    assert [c.max_normal_force for c in back.contacts] == [4.0, 0.0, 2.0]
    assert [c.min_normal_force for c in back.contacts] == [0.5, 0.0, 0.25]
    assert [c.torsional_friction for c in back.contacts] == [0.01, 0.0, 0.003]
    again = conv.geometry_to_grasp(back)
    for field in ("min_normal_force", "max_normal_force", "torsional_friction", "positions"):
        assert getattr(again, field).tolist() == getattr(g, field).tolist()
    assert again.names == NAMES and again.stamp_ns == g.stamp_ns


def test_zero_stamp_takes_the_receipt_time():
    assert conv.geometry_to_grasp(seed_geometry(), received_ns=77).stamp_ns == 77
    assert conv.geometry_to_grasp(seed_geometry(stamp_ns_=5), received_ns=77).stamp_ns == 5
    assert conv.geometry_to_grasp(seed_geometry()).stamp_ns == 0


def test_geometry_from_lists_takes_one_value_or_one_per_contact():
    flat_p = [float(x) for x in SEED_P.ravel()]
    flat_n = [float(x) for x in SEED_N.ravel()]
    msg = conv.geometry_from_lists(
        flat_p,
        flat_n,
        [0.4],
        names=list(NAMES),
        min_normal_force=[0.5],
        max_normal_force=[3.0, 0.0, INF],
        torsional_friction=[0.01],
        stamp_ns=42,
    )
    g = conv.geometry_to_grasp(msg)
    assert g.names == NAMES and g.stamp_ns == 42
    assert g.min_normal_force.tolist() == [0.5] * 3
    assert g.max_normal_force.tolist() == [3.0, INF, INF]
    assert g.torsional_friction.tolist() == [0.01] * 3
    plain = conv.geometry_to_grasp(conv.geometry_from_lists(flat_p, flat_n, [0.4], names=[""]))
    assert plain.names == ("", "", "") and not plain.has_force_bounds
    for kwargs, field in (
        ({"names": ["a", "b"]}, "geometry.names"),
        ({"min_normal_force": [0.1, 0.2]}, "geometry.min_normal_force"),
        ({"max_normal_force": [1.0, 2.0, 3.0, 4.0]}, "geometry.max_normal_force"),
        ({"torsional_friction": [0.1, 0.2]}, "geometry.torsional_friction"),
    ):
        with pytest.raises(conv.ConversionError) as err:
            conv.geometry_from_lists(flat_p, flat_n, [0.4], **kwargs)
        assert err.value.field == field


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("min_normal_force", -1.0, ">= 0"),
        ("min_normal_force", float("nan"), "finite"),
        ("min_normal_force", INF, "finite"),
        ("min_normal_force", 5e-324, "subnormal"),
        ("min_normal_force", 1e51, "MODEL_LIMIT"),
        ("max_normal_force", -2.0, "no ceiling"),
        ("max_normal_force", -INF, "no ceiling"),
        ("max_normal_force", float("nan"), "no ceiling"),
        ("max_normal_force", 1e-320, "subnormal"),
        ("max_normal_force", 1e60, "MODEL_LIMIT"),
        ("max_normal_force", 0.1, "above its max_normal_force"),  # the minimum is 0.5 there
        ("torsional_friction", -0.01, ">= 0"),
        ("torsional_friction", INF, "finite"),
        ("torsional_friction", float("nan"), "finite"),
    ],
)
def test_bad_model_values_are_refused_naming_the_contact(field, value, words):
    values = {
        "name": list(NAMES),
        "min_normal_force": [0.0, 0.5, 0.0],
        "max_normal_force": [0.0, 0.0, 0.0],
        "torsional_friction": [0.0, 0.0, 0.0],
    }
    values[field][1] = value
    with pytest.raises(conv.ConversionError) as err:
        conv.geometry_to_grasp(seed_geometry(**values))
    # (a ceiling below the minimum: the Grasp names the minimum)
    named = "min_normal_force" if words.startswith("above") else field
    assert err.value.field == f"geometry.contacts[1].{named}"
    text = str(err.value)
    assert "'index'" in text and words in text, text
    back = pickle.loads(pickle.dumps(err.value))  # (whole, as flrs_core's errors)
    assert type(back) is conv.ConversionError and (back.field, str(back)) == (err.value.field, text)


def _set(msg, i, path, value):
    obj = msg.contacts[i]
    *parents, leaf = path.split(".")
    for name in parents:
        obj = getattr(obj, name)
    setattr(obj, leaf, value)


@pytest.mark.parametrize(
    "bad, field",
    [
        # fields in Contact.msg's order: the normal's subnormal before the friction's NaN
        ([(2, "friction", float("nan")), (0, "normal.x", 5e-324)], "contacts[0].normal"),
        # within a field, a non-finite number before a subnormal one
        ([(0, "position.x", 5e-324), (1, "position.y", INF)], "contacts[1].position"),
        # every finite / subnormal test before the position limit
        ([(0, "position.x", 2e6), (1, "friction", 5e-324)], "contacts[1].friction"),
        # the names before the contact model's numbers
        ([(0, "min_normal_force", -1.0), (1, "name", "thumb")], "contacts[1].name"),
        # but every finite / subnormal / position test before the names
        ([(1, "name", "thumb"), (2, "position.z", float("nan"))], "contacts[2].position"),
        ([(1, "name", "thumb"), (2, "position.z", 2e6)], "contacts[2].position"),
        # the model's fields in order, and in each a negative number before a huge one
        ([(2, "max_normal_force", -1.0), (1, "min_normal_force", 1e60)], "contacts[1].min"),
        ([(0, "torsional_friction", 1e60), (1, "torsional_friction", -0.1)], "contacts[1].tor"),
    ],
)
def test_a_geometry_with_several_problems_reports_the_first_in_field_order(bad, field):
    msg = seed_geometry(name=list(NAMES))
    for i, path, value in bad:
        _set(msg, i, path, value)
    with pytest.raises(conv.ConversionError) as err:
        conv.geometry_to_grasp(msg)
    assert err.value.field.startswith(f"geometry.{field}"), str(err.value)


@pytest.mark.parametrize("field", ["min_normal_force", "torsional_friction"])
def test_bidirectional_contact_takes_no_minimum_and_no_torsion(field):
    msg = seed_geometry(name=list(NAMES))
    msg.contacts[2].bidirectional = True
    setattr(msg.contacts[2], field, 0.5)
    with pytest.raises(conv.ConversionError) as err:
        conv.geometry_to_grasp(msg)
    assert err.value.field == f"geometry.contacts[2].{field}"
    assert "contact 2 ('middle')" in str(err.value) and "bi-directional" in str(err.value)
    # A ceiling is fine there: it bounds the force magnitude.
    setattr(msg.contacts[2], field, 0.0)
    msg.contacts[2].max_normal_force = 3.0
    assert conv.geometry_to_grasp(msg).max_normal_force.tolist() == [INF, INF, 3.0]


def test_duplicate_names_are_refused_empty_names_are_not():
    msg = seed_geometry(name=["thumb", "", "thumb"])
    with pytest.raises(conv.ConversionError) as err:
        conv.geometry_to_grasp(msg)
    assert err.value.field == "geometry.contacts[2].name"
    assert "contact 0" in str(err.value) and "unique" in str(err.value)
    assert conv.geometry_to_grasp(seed_geometry(name=["", "", "x"])).names == ("", "", "x")


def test_unnamed_contacts_keep_todays_messages():
    msg = seed_geometry()
    msg.contacts[1].friction = float("nan")
    with pytest.raises(conv.ConversionError, match=r"^geometry\.contacts\[1\]\.friction: must be"):
        conv.geometry_to_grasp(msg)


def test_capacity_values_in_the_message():
    assert conv.capacity_value(None) == ContactForces.CAPACITY_NOT_COMPUTED
    assert conv.capacity_value(float("nan")) == ContactForces.CAPACITY_NOT_COMPUTED
    assert conv.capacity_value(INF) == conv.FLOAT_MAX
    assert conv.capacity_value(-INF) == -conv.FLOAT_MAX  # not even t = 0 holds
    assert conv.capacity_value(-0.5) == ContactForces.CAPACITY_NOT_COMPUTED
    assert conv.capacity_value(2.5) == 2.5 and conv.capacity_value(0.0) == 0.0


class _Result:
    """A SolveResult stand-in for the message writer (every field it reads)."""

    def __init__(self, m, torques):
        self.forces = np.tile([1.0, 0.5, 0.0], (m, 1))
        self.friction_margin = np.full(m, 0.1)
        self.torques = np.asarray(torques, float)
        self.status = flrs_core.Status.CONVERGED
        self.message = "ok"
        self.method = "optimal"
        self.iterations = 3
        self.residual = 0.0


def test_fill_forces_writes_names_torques_capacity_and_geometry_stamp():
    g = conv.geometry_to_grasp(
        seed_geometry(stamp_ns_=5_000_000_123, name=list(NAMES), torsional_friction=[0.5, 0.0, 0.5])
    )
    msg = ContactForces()
    conv.fill_forces(msg, _Result(3, [0.1, 0.0, -0.2]), frame_id="object", grasp=g, capacity=3.0)
    assert list(msg.names) == list(NAMES)
    assert list(msg.torques) == [0.1, 0.0, -0.2]
    assert msg.capacity == 3.0 and stamp_ns(msg.geometry_stamp) == 5_000_000_123
    # The stream reuses its message: the next solve leaves nothing of this one behind.
    plain = conv.geometry_to_grasp(seed_geometry())
    conv.fill_forces(msg, _Result(3, [0.0, 0.0, 0.0]), frame_id="object", grasp=plain)
    assert list(msg.names) == ["", "", ""] and list(msg.torques) == [0.0] * 3
    assert msg.capacity == ContactForces.CAPACITY_NOT_COMPUTED
    assert stamp_ns(msg.geometry_stamp) == 0
    # Point contacts: the torques are zero by flrs_core's contract, and not read.
    assert not plain.has_soft_contacts
    conv.fill_forces(msg, _Result(3, [0.0, 7.0, 0.0]), frame_id="object", grasp=plain)
    assert list(msg.torques) == [0.0] * 3
    # Non-finite torques are a solver failure: nothing published but the status.
    out = conv.fill_forces(msg, _Result(3, [0.0, INF, 0.0]), frame_id="object", grasp=g)
    assert out.status == ContactForces.STATUS_SOLVER_ERROR and len(out.forces) == 0


# --------------------------------------------------------------------------------------
# Markers
# --------------------------------------------------------------------------------------


def _by_ns(markers, ns):
    return sorted((m for m in markers.markers if m.ns == ns), key=lambda m: m.id)


def test_markers_show_bounds_torques_and_labels():
    g = conv.geometry_to_grasp(
        seed_geometry(
            name=["thumb", "", ""],
            min_normal_force=[0.5, 0.0, 0.0],
            max_normal_force=[2.0, 0.0, 0.0],
            torsional_friction=[0.1, 0.0, 0.0],
        )
    )
    fn0 = 1.0
    forces = np.array([[-fn0, 0.1, 0.0], [0.0, 0.3, 0.0], [0.4, 0.0, 0.0]])
    torques = np.array([0.05, 0.0, 0.0])  # half of contact 0's limit gamma f_n = 0.1
    scale = 0.5
    out = mk.result_to_markers(
        g,
        forces,
        True,
        frame_id="object",
        stamp=conv.ns_to_time(1),
        force_scale=scale,
        torques=torques,
    )
    bounds = _by_ns(out, mk.BOUNDS_NS)
    assert [m.action for m in bounds] == [Marker.ADD, Marker.DELETE, Marker.DELETE]
    # Contact 0: two circles of the cone, at f_n = 0.5 and 2 in the arrows' scale.
    pts = np.array([(q.x, q.y, q.z) for q in bounds[0].points])
    n0 = g.normals[0]
    depth = (pts - g.positions[0]) @ n0
    radial = np.linalg.norm((pts - g.positions[0]) - depth[:, None] * n0, axis=1)
    for level in (0.5, 2.0):
        on = np.isclose(depth, scale * level)
        assert on.sum() == len(pts) // 2
        np.testing.assert_allclose(radial[on], 0.4 * scale * level)
    arcs = _by_ns(out, mk.TORQUE_NS)
    assert [m.action for m in arcs] == [Marker.ADD, Marker.DELETE, Marker.DELETE]
    a = np.array([(q.x, q.y, q.z) for q in arcs[0].points]) - g.positions[0]
    t1, t2 = g.frames[0][:, 1], g.frames[0][:, 2]
    end = math.atan2(a[-1] @ t2, a[-1] @ t1) % (2 * math.pi)
    assert end == pytest.approx(0.5 * mk.TORQUE_SWEEP)  # half the limit, counter-clockwise
    heads = _by_ns(out, mk.TORQUE_HEAD_NS)
    assert heads[0].action == Marker.ADD and heads[0].type == Marker.ARROW
    labels = _by_ns(out, mk.LABEL_NS)
    assert [m.action for m in labels] == [Marker.ADD, Marker.DELETE, Marker.DELETE]
    assert "thumb" in labels[0].text and "in [0.5, 2] N" in labels[0].text
    assert "tau 0.05 N m" in labels[0].text and "0.1 m x f_n = 0.1 N m" in labels[0].text
    # Without forces (a stale command): bounds and labels stay, no moments.
    bare = mk.result_to_markers(g, None, False, frame_id="object", stamp=conv.ns_to_time(2))
    assert _by_ns(bare, mk.BOUNDS_NS)[0].action == Marker.ADD
    assert all(m.action == Marker.DELETE for m in _by_ns(bare, mk.TORQUE_NS))
    assert "|tau| <= 0.1 m x f_n" in _by_ns(bare, mk.LABEL_NS)[0].text
    # A smaller grasp afterwards deletes the extra ids in every namespace.
    two = conv.geometry_to_grasp(pinch_geometry())
    later = mk.result_to_markers(
        two, None, False, frame_id="object", stamp=conv.ns_to_time(3), previous_count=3
    )
    for ns in ("contact_forces", "friction_cones", *mk.MODEL_NAMESPACES):
        assert [m.action for m in _by_ns(later, ns) if m.id == 2] == [Marker.DELETE], ns


def test_torque_beyond_its_limit_is_drawn_red_and_clipped():
    frame = np.eye(3)
    arc, head = mk.torque_markers(
        Header(), 0, [0.0, 0.0, 0.0], frame, -0.3, 0.1, radius=1.0, line_width=0.01
    )
    assert arc.color.r > 0.8 and arc.color.b < 0.2
    end = arc.points[-1]
    assert math.atan2(end.z, end.y) == pytest.approx(-(mk.TORQUE_SWEEP - 2 * math.pi))


def test_bidirectional_ceiling_is_a_sphere():
    m = mk.bound_marker(
        Header(),
        0,
        [0.0, 0.0, 0.0],
        np.eye(3),
        0.5,
        0.0,
        2.0,
        True,
        force_scale=0.5,
        line_width=0.01,
    )
    pts = np.array([(q.x, q.y, q.z) for q in m.points])
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 1.0)


# --------------------------------------------------------------------------------------
# solver_node: service, topics, parameters
# --------------------------------------------------------------------------------------


def _request(q, geometry=None, method="auto", capacity=False) -> SolveGrasp.Request:
    req = SolveGrasp.Request()
    req.wrench = conv.array_to_wrench(q)
    if geometry is not None:
        req.geometry = geometry
    req.method = method
    req.report_capacity = capacity
    return req


def test_service_solves_with_bounds_and_torsion(solver_harness):
    h = solver_harness(command_timeout=0.0)
    geo = pinch_geometry(stamp=3_000_000_007)
    res = h.call(_request(Q_TWIST, geo))
    assert res.success, res.message
    r = res.result
    assert list(r.names) == ["left", "right"]
    assert stamp_ns(r.geometry_stamp) == 3_000_000_007
    fn = check_model(
        PINCH_P,
        PINCH_N,
        [PINCH_MU] * 2,
        [0.0, 0.0],
        [F_MAX, F_MAX],
        [GAMMA, GAMMA],
        forces_array(r),
        list(r.torques),
        Q_TWIST,
    )
    # Only torsion holds a moment about the line through the contacts.
    assert -r.torques[0] + r.torques[1] == pytest.approx(M_X, rel=1e-7)
    assert np.all(fn >= M_X / (2 * GAMMA) * (1 - 1e-7))
    assert r.capacity == ContactForces.CAPACITY_NOT_COMPUTED  # not asked for
    # The same geometry with point contacts cannot hold it; with ceilings below the
    # grip it needs, neither can the soft one.
    assert h.call(_request(Q_TWIST, pinch_geometry(gamma=0.0))).result.status == (
        ContactForces.STATUS_INFEASIBLE
    )
    low = pinch_geometry(max_normal_force=0.2)  # needs 0.25 N per contact
    assert h.call(_request(Q_TWIST, low)).result.status == ContactForces.STATUS_INFEASIBLE


def test_service_with_a_minimum_grip(solver_harness):
    h = solver_harness()
    geo = seed_geometry(name=list(NAMES), min_normal_force=[0.5, 0.5, 0.5])
    q = np.zeros(6)  # a zero wrench: the minimum grip alone holds the object
    res = h.call(_request(q, geo))
    assert res.success, res.message
    fn = check_model(
        SEED_P,
        SEED_N,
        [0.4] * 3,
        [0.5] * 3,
        [INF] * 3,
        [0.0] * 3,
        forces_array(res.result),
        list(res.result.torques),
        q,
    )
    assert np.all(fn >= 0.5 - 1e-9) and list(res.result.torques) == [0.0, 0.0, 0.0]
    assert list(res.result.names) == list(NAMES)


def test_service_reports_capacity_when_asked(solver_harness):
    h = solver_harness()
    res = h.call(_request(Q_TWIST, pinch_geometry(), capacity=True))
    assert res.success, res.message
    assert res.result.capacity == pytest.approx(TWIST_CAPACITY, rel=1e-6)
    unbounded = h.call(_request(Q_TWIST, pinch_geometry(max_normal_force=0.0), capacity=True))
    assert unbounded.result.capacity == conv.FLOAT_MAX  # +inf: nothing bounds it


@pytest.mark.parametrize(
    "field, value, contact_words",
    [
        ("max_normal_force", -1.0, "contacts[1].max_normal_force"),
        ("torsional_friction", float("nan"), "contacts[1].torsional_friction"),
        ("min_normal_force", 9.0, "contacts[1].min_normal_force"),  # above the ceiling 1
    ],
)
def test_bad_request_geometry_is_refused_and_the_node_keeps_running(
    solver_harness, field, value, contact_words
):
    h = solver_harness(command_timeout=0.0)
    geo = pinch_geometry()
    setattr(geo.contacts[1], field, value)
    res = h.call(_request(Q_TWIST, geo))
    assert not res.success
    assert res.result.status == ContactForces.STATUS_INVALID_INPUT
    assert contact_words in res.message and "'right'" in res.message, res.message
    assert "np." not in res.message, res.message  # plain numbers, not numpy reprs
    assert h.node.rejected["request"] == 1
    # Still answering: the stream and the service.
    assert h.answer(h.probe.send([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])).converged
    assert h.call(_request([0.5, 0.0, 0.0, 0.0, 0.0, 0.0], method="auto")).success


def test_bad_topic_geometry_is_refused_naming_the_contact(solver_harness):
    h = solver_harness(command_timeout=0.0)
    before = h.node.grasp
    bad = seed_geometry(stamp_ns_=9_000_000_001, name=list(NAMES))
    bad.contacts[2].max_normal_force = -3.0
    h.probe.geometry_pub.publish(bad)
    answer = h.answer(9_000_000_001)
    assert answer.status == ContactForces.STATUS_INVALID_INPUT
    assert "geometry.contacts[2].max_normal_force" in answer.message
    assert "'middle'" in answer.message and "no ceiling" in answer.message
    assert h.node.grasp is before
    assert h.answer(h.probe.send([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])).converged


def test_geometry_stamp_is_carried_on_the_stream(solver_harness):
    h = solver_harness(command_timeout=0.0)
    first = h.answer(h.probe.send([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    # The default geometry: stamped when the node took it, before it solved with it.
    default_stamp = stamp_ns(first.geometry_stamp)
    assert 0 < default_stamp <= stamp_ns(first.header.stamp)
    assert default_stamp == h.node.grasp.stamp_ns
    geo = seed_geometry(stamp_ns_=default_stamp + 1000, name=list(NAMES))
    h.probe.geometry_pub.publish(geo)
    assert h.spin_until(lambda: h.node.grasp.stamp_ns == default_stamp + 1000)
    answer = h.answer(h.probe.send([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
    assert stamp_ns(answer.geometry_stamp) == default_stamp + 1000
    assert list(answer.names) == list(NAMES)
    # A geometry without a stamp: the instant the node took it.
    before = h.node.get_clock().now().nanoseconds
    h.probe.geometry_pub.publish(seed_geometry(stamp_ns_=0))
    assert h.spin_until(lambda: h.node.grasp.names == ("", "", ""))
    taken = h.node.grasp.stamp_ns
    assert before <= taken <= h.node.get_clock().now().nanoseconds
    answer = h.answer(h.probe.send([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    assert stamp_ns(answer.geometry_stamp) == taken and list(answer.names) == ["", "", ""]


def test_capacity_is_published_when_the_parameter_asks(solver_harness):
    h = solver_harness(**pinch_parameters(report_capacity=True))
    assert h.node.grasp.names == ("left", "right")
    answer = h.answer(h.probe.send(Q_TWIST))
    assert answer.converged, answer.message
    assert answer.capacity == pytest.approx(TWIST_CAPACITY, rel=1e-6)
    assert list(answer.names) == ["left", "right"]
    assert -answer.torques[0] + answer.torques[1] == pytest.approx(M_X, rel=1e-7)
    # Twice the command: half the capacity.
    double = h.answer(h.probe.send(2 * Q_TWIST))
    assert double.capacity == pytest.approx(TWIST_CAPACITY / 2, rel=1e-6)
    # Switched off at run time: not computed.
    assert h.node.set_parameters([Parameter("report_capacity", value=False)])[0].successful
    off = h.answer(h.probe.send(Q_TWIST))
    assert off.capacity == ContactForces.CAPACITY_NOT_COMPUTED


def test_capacity_is_not_computed_by_default(solver_harness, monkeypatch):
    called = []
    monkeypatch.setattr(conv, "wrench_capacity", lambda *a: called.append(a) or 1.0)
    h = solver_harness(command_timeout=0.0)
    answer = h.answer(h.probe.send([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert answer.capacity == ContactForces.CAPACITY_NOT_COMPUTED and not called


@pytest.mark.parametrize("no_ceiling", [[0.0], [INF], [0.0, INF]])
def test_no_ceiling_in_parameters_both_ways(solver_harness, no_ceiling):
    h = solver_harness(**pinch_parameters(geometry__max_normal_force=no_ceiling))
    assert h.node.grasp.max_normal_force.tolist() == [INF, INF]
    assert h.node.grasp.torsional_friction.tolist() == [GAMMA, GAMMA]


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("geometry.max_normal_force", [1.0, -2.0], "contacts[1].max_normal_force"),
        ("geometry.min_normal_force", [0.0, 2.0], "contacts[1].min_normal_force"),
        ("geometry.torsional_friction", [-0.1], "contacts[0].torsional_friction"),
        ("geometry.names", ["same", "same"], "contacts[1].name"),
        ("geometry.names", ["a", "b", "c"], "geometry.names"),
        ("geometry.max_normal_force", [1.0, 2.0, 3.0], "geometry.max_normal_force"),
    ],
)
def test_bad_default_geometry_parameters_are_refused(solver_harness, name, value, words):
    h = solver_harness(**pinch_parameters())
    before = h.node.grasp
    (res,) = h.node.set_parameters([Parameter(name, value=value)])
    assert not res.successful and words in res.reason, res.reason
    assert h.node.grasp is before
    assert list(h.node.get_parameter(name).value) != value
    assert h.answer(h.probe.send([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])).status in (
        ContactForces.STATUS_CONVERGED,
        ContactForces.STATUS_INFEASIBLE,
    )


def test_default_geometry_parameters_carry_the_model(solver_harness):
    h = solver_harness(command_timeout=0.0)
    assert not h.node.grasp.has_force_bounds and not h.node.grasp.has_soft_contacts
    res = h.node.set_parameters_atomically(
        [
            Parameter("geometry.names", value=list(NAMES)),
            Parameter("geometry.min_normal_force", value=[0.1]),
            Parameter("geometry.max_normal_force", value=[5.0, 0.0, 4.0]),
            Parameter("geometry.torsional_friction", value=[0.0, 0.01, 0.0]),
        ]
    )
    assert res.successful, res.reason
    g = h.node.grasp
    assert g.names == NAMES
    assert g.min_normal_force.tolist() == [0.1] * 3
    assert g.max_normal_force.tolist() == [5.0, INF, 4.0]
    assert g.torsional_friction.tolist() == [0.0, 0.01, 0.0]


def test_config_file_has_the_model_parameters():
    from flrs_ros.solver_node import DEFAULTS, PARAMETERS

    descriptions = {p.name: p.description for p in PARAMETERS}
    packaged = packaged_defaults("solver_node")
    for name in (
        "report_capacity",
        "geometry.names",
        "geometry.min_normal_force",
        "geometry.max_normal_force",
        "geometry.torsional_friction",
    ):
        assert packaged[name] == DEFAULTS[name], name
        assert descriptions[name], name
    assert packaged["geometry.max_normal_force"] == [conv.NO_CEILING]


def test_markers_of_the_node_show_the_torsional_moments(solver_harness):
    h = solver_harness(**pinch_parameters())
    answer = h.answer(h.probe.send(Q_TWIST))
    assert answer.converged, answer.message

    def drawn():
        return h.probe.markers and any(
            m.ns == mk.TORQUE_NS and m.action == Marker.ADD for m in h.probe.markers[-1].markers
        )

    assert h.spin_until(drawn)
    last = h.probe.markers[-1]
    labels = _by_ns(last, mk.LABEL_NS)
    assert [m.text.splitlines()[0] for m in labels] == ["left", "right"]
    assert all("<= 1 N" in m.text or "1] N" in m.text for m in labels)
    assert [m.action for m in _by_ns(last, mk.BOUNDS_NS)] == [Marker.ADD, Marker.ADD]
    assert [m.action for m in _by_ns(last, mk.TORQUE_NS)] == [Marker.ADD, Marker.ADD]


def test_model_fields_cross_the_wire(solver_harness):
    """A geometry with every new field, +inf for one ceiling, published on the topic."""
    h = solver_harness(command_timeout=0.0)
    geo = pinch_geometry(stamp=8_000_000_008)
    geo.contacts[0].max_normal_force = INF
    geo.contacts[1].min_normal_force = 0.25
    h.probe.geometry_pub.publish(geo)
    assert h.spin_until(lambda: h.node.grasp.stamp_ns == 8_000_000_008)
    g = h.node.grasp
    assert g.names == ("left", "right")
    assert g.max_normal_force.tolist() == [INF, F_MAX]
    assert g.min_normal_force.tolist() == [0.0, 0.25]
    assert g.torsional_friction.tolist() == [GAMMA, GAMMA]
    answer = h.answer(h.probe.send(Q_TWIST))
    assert answer.converged, answer.message
    assert list(answer.names) == ["left", "right"] and len(answer.torques) == 2
    assert stamp_ns(answer.geometry_stamp) == 8_000_000_008
    check_model(
        PINCH_P,
        PINCH_N,
        [PINCH_MU] * 2,
        [0.0, 0.25],
        [INF, F_MAX],
        [GAMMA, GAMMA],
        forces_array(answer),
        list(answer.torques),
        Q_TWIST,
    )


def _special_rows(rng, m):
    """Contact-table rows whose numbers are drawn from the boundaries of every check:
    zeros of both signs, subnormals and the smallest normal number, the position and
    model limits and just beyond, infinities, NaN, and values whose sum overflows."""
    specials = [
        0.0,
        -0.0,
        1.0,
        -1.0,
        0.5,
        1e-310,
        -1e-310,
        5e-324,
        conv.SUBNORMAL_BELOW,
        -conv.SUBNORMAL_BELOW,
        float(np.nextafter(conv.SUBNORMAL_BELOW, 0.0)),
        -float(np.nextafter(conv.SUBNORMAL_BELOW, 0.0)),
        conv.POSITION_LIMIT,
        -conv.POSITION_LIMIT,
        float(np.nextafter(conv.POSITION_LIMIT, np.inf)),
        -float(np.nextafter(conv.POSITION_LIMIT, np.inf)),
        conv.MODEL_LIMIT,
        float(np.nextafter(conv.MODEL_LIMIT, np.inf)),
        math.inf,
        -math.inf,
        math.nan,
        1e308,
    ]
    rows = []
    for _ in range(m):
        row = list(rng.normal(size=11))
        row[8] = row[9] = row[10] = 0.0  # (today's model, unless a special lands there)
        for k in rng.choice(11, size=int(rng.integers(0, 3)), replace=False):
            row[k] = float(specials[rng.integers(len(specials))])
        rows.append(tuple(float(x) for x in row))
    return rows


def _finite_but_overflows(values):
    return all(map(math.isfinite, values)) and not math.isfinite(sum(values))


def test_the_fast_verdict_on_a_geometry_s_numbers_is_the_full_checks_one():
    """``_plain_numbers`` (Python floats) passes a table exactly when ``_check_numbers``
    and ``_check_model`` (numpy, naming the first bad number) both pass it, and then
    says which parts of the contact model are in use as ``_contact_model`` finds them."""
    rng = np.random.default_rng(8)
    verdicts = {"plain": 0, "refused": 0}
    for _ in range(4000):
        m = int(rng.integers(1, 6))
        rows = _special_rows(rng, m)
        table = np.array(rows, dtype=np.float64)
        names = ("",) * m
        try:
            conv._check_numbers(table, names)
            conv._check_model(table, names)
        except conv.ConversionError:
            passed = False
        else:
            passed = True
        plain = conv._plain_numbers(rows)
        if any(_finite_but_overflows(r[3:8]) for r in rows):
            assert plain is None  # (its test is a finite sum: the checks decide)
            verdicts["deferred"] = verdicts.get("deferred", 0) + 1
            continue
        assert (plain is not None) == passed, rows
        verdicts["plain" if passed else "refused"] += 1
        if passed:
            model = conv._contact_model(table)
            assert plain == (
                "min_normal_force" in model,
                "max_normal_force" in model,
                "torsional_friction" in model,
            ), rows
    assert verdicts["plain"] > 500 and verdicts["refused"] > 500, verdicts
    # finite numbers whose sum overflows: valid, but the fast test defers to the checks
    rows = [(0.0, 0.0, 0.0, 1e308, 1e308, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0)]
    conv._check_numbers(np.array(rows), ("",))
    assert conv._plain_numbers(rows) is None

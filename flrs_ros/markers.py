"""RViz markers of a solve: force arrows, friction cones and the contact model.

:func:`result_to_markers` draws, per contact, the force arrow and the friction cone, and
the contact model's markers (issue 14; id = contact index in each namespace, so a viewer
replaces them in place; a contact without the feature gets a ``DELETE`` in that
namespace, so nothing of an earlier geometry stays on screen):

* ``force_bounds`` -- the normal force bounds, in the force arrows' own scale
  (``force_scale`` [m/N] from the contact point): the circles where the friction cone
  meets the planes ``f_n = min_normal_force`` and ``f_n = max_normal_force``.  The
  arrow of a valid force ends inside the cone between the two circles.  For a
  bidirectional contact with a ceiling: three great circles of the sphere ``|f| =
  max_normal_force``.
* ``contact_torques`` and ``contact_torque_heads`` -- a soft finger's moment tau about
  its normal: an arc around the normal, in the tangent plane at the contact, whose sweep
  is tau's share of its limit ``gamma f_n`` (a full limit is three quarters of a turn),
  counter-clockwise about the inward normal for tau > 0 (right-hand rule), with an
  arrow head at its end.  Nothing while no forces are shown.
* ``contact_labels`` -- a text beside each named, bounded or soft contact: its name, the
  normal force and its bounds, the moment and its limit.

:func:`clear_markers` empties the topic.  Pure functions of numbers, a
:class:`flrs_core.Grasp` and ``std_msgs/Header``: no rclpy, no node.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from flrs_core import Grasp

__all__ = [
    "FORCE_NS",
    "CONE_NS",
    "result_to_markers",
    "clear_markers",
    "BOUNDS_NS",
    "TORQUE_NS",
    "TORQUE_HEAD_NS",
    "LABEL_NS",
    "MODEL_NAMESPACES",
    "TORQUE_SWEEP",
    "bound_marker",
    "torque_markers",
    "label_marker",
    "label_text",
]

FORCE_NS = "contact_forces"
CONE_NS = "friction_cones"
BOUNDS_NS = "force_bounds"
TORQUE_NS = "contact_torques"
TORQUE_HEAD_NS = "contact_torque_heads"
LABEL_NS = "contact_labels"
#: The contact model's namespaces (result_to_markers deletes left-over ids there too).
MODEL_NAMESPACES = (BOUNDS_NS, TORQUE_NS, TORQUE_HEAD_NS, LABEL_NS)

#: Sweep [rad] of the torque arc when |tau| is at its limit gamma f_n.
TORQUE_SWEEP = 1.5 * math.pi

_GREEN = ColorRGBA(r=0.1, g=0.8, b=0.2, a=1.0)
_RED = ColorRGBA(r=0.9, g=0.1, b=0.1, a=1.0)
_CONE = ColorRGBA(r=0.2, g=0.4, b=1.0, a=0.6)
_BOUND = ColorRGBA(r=0.95, g=0.6, b=0.1, a=0.9)
_TORQUE = ColorRGBA(r=0.8, g=0.2, b=0.8, a=1.0)
_TORQUE_OVER = ColorRGBA(r=0.9, g=0.1, b=0.1, a=1.0)
_TEXT = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)


def _point(v) -> Point:
    return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _circle(centre, u, v, radius, segments) -> list:
    """LINE_LIST points of the circle ``centre + radius (cos a u + sin a v)``."""
    angles = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    rim = [centre + radius * (math.cos(a) * u + math.sin(a) * v) for a in angles]
    pts = []
    for k in range(segments):
        pts += [_point(rim[k]), _point(rim[k + 1])]
    return pts


def _deleted(header, ns: str, i: int) -> Marker:
    return Marker(header=header, ns=ns, id=i, action=Marker.DELETE)


def bound_marker(
    header,
    i: int,
    position,
    frame,
    friction: float,
    min_normal_force: float,
    max_normal_force: float,
    bidirectional: bool,
    *,
    force_scale: float,
    line_width: float,
    segments: int = 24,
) -> Marker:
    """LINE_LIST of contact ``i``'s normal force bounds (``force_bounds``), or a DELETE
    when it has none (minimum 0 and no ceiling) or ``force_scale`` is 0.

    ``frame`` (3, 3) columns (n, t1, t2) of the contact (``Grasp.frames[i]``); forces
    [N] are drawn as lengths ``force_scale * f`` [m] from ``position``.
    """
    n, t1, t2 = frame[:, 0], frame[:, 1], frame[:, 2]
    p = np.asarray(position, dtype=np.float64)
    pts: list = []
    if force_scale > 0.0:
        if bidirectional:
            if math.isfinite(max_normal_force):
                r = force_scale * max_normal_force
                for u, v in ((t1, t2), (n, t1), (n, t2)):
                    pts += _circle(p, u, v, r, segments)
        else:
            for fn in (min_normal_force, max_normal_force):
                if fn > 0.0 and math.isfinite(fn):
                    d = force_scale * fn
                    pts += _circle(p + d * n, t1, t2, friction * d, segments)
    if not pts:
        return _deleted(header, BOUNDS_NS, i)
    marker = Marker(header=header, ns=BOUNDS_NS, id=i, type=Marker.LINE_LIST)
    marker.action = Marker.ADD
    marker.points = pts
    marker.scale.x = line_width
    marker.color = _BOUND
    marker.pose.orientation.w = 1.0
    return marker


def torque_markers(
    header,
    i: int,
    position,
    frame,
    torque: float | None,
    limit: float,
    *,
    radius: float,
    line_width: float,
    segments: int = 32,
) -> tuple[Marker, Marker]:
    """The arc and the arrow head of contact ``i``'s moment ``torque`` [N m] about its
    normal, whose limit is ``limit = gamma f_n`` [N m] (``contact_torques``,
    ``contact_torque_heads``); DELETEs for ``torque`` None (no forces shown) or a
    point contact (``limit`` and ``torque`` 0).

    The arc starts on the contact's first tangent and sweeps ``TORQUE_SWEEP * tau /
    limit`` (at most ``TORQUE_SWEEP``; red beyond the limit) about the inward normal.
    """
    if torque is None or (torque == 0.0 and limit <= 0.0):
        return _deleted(header, TORQUE_NS, i), _deleted(header, TORQUE_HEAD_NS, i)
    t1, t2 = frame[:, 1], frame[:, 2]
    p = np.asarray(position, dtype=np.float64)
    share = torque / limit if limit > 0.0 else math.copysign(math.inf, torque)
    over = abs(share) > 1.0 + 1e-9
    sweep = TORQUE_SWEEP * max(-1.0, min(1.0, share))
    angles = np.linspace(0.0, sweep, segments + 1)
    arc_pts = [_point(p + radius * (math.cos(a) * t1 + math.sin(a) * t2)) for a in angles]
    arc = Marker(header=header, ns=TORQUE_NS, id=i, type=Marker.LINE_STRIP)
    arc.action = Marker.ADD
    arc.points = arc_pts
    arc.scale.x = line_width
    arc.color = _TORQUE_OVER if over else _TORQUE
    arc.pose.orientation.w = 1.0
    head = Marker(header=header, ns=TORQUE_HEAD_NS, id=i)
    if sweep == 0.0:
        head.action = Marker.DELETE
        return arc, head
    # The head points along the arc's tangent at its end, one tenth of the radius long.
    end = sweep
    tangent = math.copysign(1.0, sweep) * (-math.sin(end) * t1 + math.cos(end) * t2)
    tip = p + radius * (math.cos(end) * t1 + math.sin(end) * t2)
    head.type = Marker.ARROW
    head.action = Marker.ADD
    head.points = [_point(tip - 0.3 * radius * tangent), _point(tip)]
    head.scale = Vector3(x=line_width, y=3.0 * line_width, z=0.15 * radius)
    head.color = arc.color
    head.pose.orientation.w = 1.0
    return arc, head


def label_text(
    i: int,
    name: str,
    min_normal_force: float,
    max_normal_force: float,
    torsional_friction: float,
    bidirectional: bool,
    normal_force: float | None = None,
    torque: float | None = None,
) -> str:
    """The text of contact ``i``'s label, e.g.::

        index_tip
        f_n 2.1 N in [0.5, 5] N
        tau 0.012 N m, |tau| <= 0.006 m x f_n = 0.0126 N m

    ``normal_force`` and ``torque`` None (no forces shown): the bounds alone.
    """
    lines = [name or f"contact {i}"]
    fn = "" if normal_force is None else f"{normal_force:.3g} N "
    if bidirectional:
        if math.isfinite(max_normal_force):
            lines.append(f"|f| <= {max_normal_force:.3g} N")
    elif min_normal_force > 0.0 or math.isfinite(max_normal_force):
        top = f"{max_normal_force:.3g}" if math.isfinite(max_normal_force) else "inf"
        lines.append(f"f_n {fn}in [{min_normal_force:.3g}, {top}] N")
    elif fn:
        lines.append(f"f_n {fn.strip()}")
    if torsional_friction > 0.0:
        if torque is None or normal_force is None:
            lines.append(f"|tau| <= {torsional_friction:.3g} m x f_n")
        else:
            lines.append(
                f"tau {torque:.3g} N m, |tau| <= {torsional_friction:.3g} m x f_n = "
                f"{torsional_friction * max(normal_force, 0.0):.3g} N m"
            )
    return "\n".join(lines)


def label_marker(header, i: int, position, normal, text: str | None, *, height: float) -> Marker:
    """TEXT_VIEW_FACING ``text`` beside contact ``i`` (``contact_labels``), set off from
    the contact outwards (against the inward ``normal``) by two text heights; DELETE for
    ``text`` None."""
    if text is None:
        return _deleted(header, LABEL_NS, i)
    p = np.asarray(position, dtype=np.float64) - 2.0 * height * np.asarray(normal)
    marker = Marker(header=header, ns=LABEL_NS, id=i, type=Marker.TEXT_VIEW_FACING)
    marker.action = Marker.ADD
    marker.pose.position = _point(p)
    marker.pose.orientation.w = 1.0
    marker.scale.z = height
    marker.color = _TEXT
    marker.text = text
    return marker


def _cone_lines(apex, frame, mu, length, segments) -> list:
    """LINE_LIST points of a friction cone: generators from the apex and the rim circle.

    The cone opens along the inward normal ``frame[:, 0]`` with half-angle atan(mu);
    its axis has length ``length``.
    """
    n, t1, t2 = frame[:, 0], frame[:, 1], frame[:, 2]
    radius = mu * length
    angles = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    rim = [apex + length * n + radius * (math.cos(a) * t1 + math.sin(a) * t2) for a in angles]
    pts = []
    for k in range(segments):
        pts += [_point(apex), _point(rim[k])]
        pts += [_point(rim[k]), _point(rim[(k + 1) % segments])]
    return pts


def result_to_markers(
    grasp: Grasp,
    forces,
    converged: bool,
    *,
    frame_id: str,
    stamp: Time,
    force_scale: float = 0.25,
    cone_length: float | None = None,
    cone_segments: int = 16,
    previous_count: int = 0,
    torques=None,
) -> MarkerArray:
    """An arrow per contact force and a LINE_LIST friction cone per contact, and the
    contact model's markers (:mod:`flrs_ros.markers`): force bounds, torsional moments
    (``torques`` (m,) [N m], the result's; None: none drawn), labels.

    Namespaces ``contact_forces`` and ``friction_cones`` (and those of
    ``markers.MODEL_NAMESPACES``), id = contact index (stable, so a viewer replaces
    markers in place).  Arrows run from the contact point to ``p + force_scale * f``
    (``force_scale`` in m/N), green when ``converged``, red otherwise; ``forces=None``
    draws no arrows (and no moments).  Bi-directional contacts get no cone.  Ids
    ``m .. previous_count-1`` left over from a larger earlier grasp are deleted.
    """
    m = grasp.m
    size = grasp.scale if grasp.scale > 0 else 1.0
    length = 0.3 * size if cone_length is None else cone_length
    header = Header(stamp=stamp, frame_id=frame_id)
    markers = []
    forces = None if forces is None else np.asarray(forces, dtype=np.float64).reshape(-1, 3)
    if forces is not None and forces.shape[0] != m:
        forces = None
    torques = None if torques is None else np.asarray(torques, dtype=np.float64).reshape(-1)
    if forces is None or (torques is not None and torques.shape[0] != m):
        torques = None
    names = getattr(grasp, "names", ("",) * m)
    lo, hi, gamma = grasp.min_normal_force, grasp.max_normal_force, grasp.torsional_friction
    normal_forces = None if forces is None else np.sum(forces * grasp.normals, axis=1)
    for i in range(m):
        p = grasp.positions[i]
        arrow = Marker(header=header, ns=FORCE_NS, id=i)
        if forces is None or forces.shape[0] != m:
            arrow.action = Marker.DELETE
        else:
            arrow.type = Marker.ARROW
            arrow.action = Marker.ADD
            arrow.points = [_point(p), _point(p + force_scale * forces[i])]
            arrow.scale = Vector3(x=0.02 * size, y=0.04 * size, z=0.06 * size)
            arrow.color = _GREEN if converged else _RED
            arrow.pose.orientation.w = 1.0
        markers.append(arrow)
        cone = Marker(header=header, ns=CONE_NS, id=i)
        if grasp.bidirectional[i]:
            cone.action = Marker.DELETE
        else:
            cone.type = Marker.LINE_LIST
            cone.action = Marker.ADD
            cone.points = _cone_lines(
                p, grasp.frames[i], float(grasp.friction[i]), length, cone_segments
            )
            cone.scale.x = 0.005 * size
            cone.color = _CONE
            cone.pose.orientation.w = 1.0
        markers.append(cone)
        frame = grasp.frames[i]
        bidirectional = bool(grasp.bidirectional[i])
        markers.append(
            bound_marker(
                header,
                i,
                p,
                frame,
                float(grasp.friction[i]),
                float(lo[i]),
                float(hi[i]),
                bidirectional,
                force_scale=force_scale,
                line_width=0.005 * size,
            )
        )
        fn = None if normal_forces is None else float(normal_forces[i])
        tau = None if torques is None else float(torques[i])
        limit = 0.0 if fn is None else float(gamma[i]) * max(fn, 0.0)
        markers.extend(
            torque_markers(
                header, i, p, frame, tau, limit, radius=0.12 * size, line_width=0.005 * size
            )
        )
        labelled = bool(names[i]) or lo[i] > 0.0 or math.isfinite(hi[i]) or gamma[i] > 0.0
        text = None
        if labelled:
            text = label_text(
                i, names[i], float(lo[i]), float(hi[i]), float(gamma[i]), bidirectional, fn, tau
            )
        markers.append(label_marker(header, i, p, grasp.normals[i], text, height=0.05 * size))
    for i in range(m, previous_count):
        for ns in (FORCE_NS, CONE_NS, *MODEL_NAMESPACES):
            markers.append(Marker(header=header, ns=ns, id=i, action=Marker.DELETE))
    return MarkerArray(markers=markers)


def clear_markers(*, frame_id: str, stamp: Time) -> MarkerArray:
    """One ``DELETEALL`` marker (empty ``ns``: every namespace of this topic).

    Sent when the node stops showing forces (deactivate, shutdown): ``contact_markers``
    is latched, so without it a viewer, or one that subscribes later, keeps showing the
    last forces of a node that no longer answers.
    """
    return MarkerArray(
        markers=[Marker(header=Header(stamp=stamp, frame_id=frame_id), action=Marker.DELETEALL)]
    )

"""RViz markers of the contact model (issue 14): force bounds, torsional moments, labels.

:func:`flrs_ros.conversions.result_to_markers` draws, per contact, the force arrow and
the friction cone, and adds the markers built here (id = contact index in each
namespace, so a viewer replaces them in place; a contact without the feature gets a
``DELETE`` in that namespace, so nothing of an earlier geometry stays on screen):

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

Pure functions of numbers and ``std_msgs/Header``: no rclpy, no node.
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import Point, Vector3
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker

__all__ = [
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

BOUNDS_NS = "force_bounds"
TORQUE_NS = "contact_torques"
TORQUE_HEAD_NS = "contact_torque_heads"
LABEL_NS = "contact_labels"
#: Every namespace this module draws in (result_to_markers deletes left-over ids there).
MODEL_NAMESPACES = (BOUNDS_NS, TORQUE_NS, TORQUE_HEAD_NS, LABEL_NS)

#: Sweep [rad] of the torque arc when |tau| is at its limit gamma f_n.
TORQUE_SWEEP = 1.5 * math.pi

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

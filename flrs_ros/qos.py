"""The quality-of-service profiles of the nodes' topics, built in one place.

Every topic of the project is reliable and keeps the last ``depth`` samples; latched
topics (geometry, markers) are also TRANSIENT_LOCAL, so that a late subscriber gets the
last sample, like a static transform.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["reliable", "with_depth", "SOLVE_SERVICE"]


def reliable(depth: int, *, latched: bool = False) -> QoSProfile:
    """Reliable, KEEP_LAST ``depth``; TRANSIENT_LOCAL when ``latched``, else VOLATILE."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE),
    )


def with_depth(qos: QoSProfile, depth: int) -> QoSProfile:
    """``qos`` with another history depth."""
    return QoSProfile(
        history=qos.history,
        depth=int(depth),
        reliability=qos.reliability,
        durability=qos.durability,
    )


#: The solve service, both ends: 100 requests (and answers) may wait for an executor;
#: rclpy's default keeps 10 and drops older requests unanswered when a busy machine
#: delays the node.
SOLVE_SERVICE = reliable(100)

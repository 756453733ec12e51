"""The quality-of-service profiles of the nodes' topics, built in one place.

Every topic of the project is reliable and keeps the last ``depth`` samples; latched
topics (geometry, markers) are also TRANSIENT_LOCAL, so that a late subscriber gets the
last sample, like a static transform.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["reliable", "with_depth"]


def reliable(depth: int, *, latched: bool = False) -> QoSProfile:
    """Reliable, KEEP_LAST ``depth``; TRANSIENT_LOCAL when ``latched``, else VOLATILE."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth),
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def with_depth(qos: QoSProfile, depth: int) -> QoSProfile:
    """``qos`` with another history depth."""
    return QoSProfile(history=qos.history, depth=int(depth), reliability=qos.reliability,
                      durability=qos.durability)

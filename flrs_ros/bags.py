"""rosbag2 files (sqlite3 and MCAP) for the load generator, without a ROS install.

The ``rosbags`` package (the ``bags`` extra) reads and writes the files; the messages
themselves are (de)serialized by rclpy (``rclpy.serialization``), so that what goes into
a bag is byte for byte what the node would publish, and what comes out is an ordinary
rclpy message.  rosbags only needs the message definitions for the bag's metadata
(MCAP schemas, type hashes): the standard ones come with its ROS 2 Kilted type store,
flrs_interfaces' are read from the installed package's ``share/flrs_interfaces/msg``
(so a bag always describes the message layout the node was built with).

This is the only module of the project that imports rosbags.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = [
    "BagRecorder",
    "ReplayItem",
    "read_replay",
    "typestore",
    "STORAGES",
    "WRENCH_TYPE",
    "GEOMETRY_TYPE",
    "FORCES_TYPE",
    "missing_rosbags",
]

WRENCH_TYPE = "geometry_msgs/msg/WrenchStamped"
GEOMETRY_TYPE = "flrs_interfaces/msg/ContactGeometry"
FORCES_TYPE = "flrs_interfaces/msg/ContactForces"
#: Storage plugins a recording can use; rosbag2's default since Iron is mcap.
STORAGES = ("mcap", "sqlite3")
_FLRS_MSGS = ("Contact", "ContactGeometry", "ContactForces")


def missing_rosbags() -> str | None:
    """Why bags cannot be used here (rosbags not installed), or None."""
    try:
        import rosbags.rosbag2  # noqa: F401
    except ImportError:
        return (
            "reading or writing bags needs the 'rosbags' package: "
            "pip install 'flrs_ros[bags]' (or pip install rosbags)"
        )
    return None


def _msg_dirs():
    """Folders that may hold flrs_interfaces' .msg files, most trusted first."""
    try:
        import flrs_interfaces

        prefix = Path(flrs_interfaces.__file__).resolve().parents[4]
        yield prefix / "share" / "flrs_interfaces" / "msg"
    except (ImportError, IndexError):
        pass
    yield Path(sys.prefix) / "share" / "flrs_interfaces" / "msg"
    for entry in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if entry:
            yield Path(entry) / "share" / "flrs_interfaces" / "msg"
    yield Path(__file__).resolve().parents[1] / "flrs_interfaces_py" / "msg"


_TYPESTORE = None


def typestore():
    """rosbags' ROS 2 Kilted type store with flrs_interfaces' messages registered."""
    global _TYPESTORE
    if _TYPESTORE is not None:
        return _TYPESTORE
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_KILTED)
    folder = next(
        (d for d in _msg_dirs() if all((d / f"{n}.msg").is_file() for n in _FLRS_MSGS)), None
    )
    if folder is None:
        raise ValueError(
            "cannot find flrs_interfaces' .msg files (looked in "
            + ", ".join(str(d) for d in _msg_dirs())
            + ")"
        )
    types = {}
    for name in _FLRS_MSGS:
        text = (folder / f"{name}.msg").read_text(encoding="utf-8")
        types.update(get_types_from_msg(text, f"flrs_interfaces/msg/{name}"))
    store.register(types)
    _TYPESTORE = store
    return store


def _python_type(msgtype: str):
    if msgtype == WRENCH_TYPE:
        from geometry_msgs.msg import WrenchStamped

        return WrenchStamped
    if msgtype == GEOMETRY_TYPE:
        from flrs_interfaces.msg import ContactGeometry

        return ContactGeometry
    if msgtype == FORCES_TYPE:
        from flrs_interfaces.msg import ContactForces

        return ContactForces
    raise ValueError(f"no Python type for {msgtype}")


class ReplayItem:
    """One message of a replay, in bag order: ``kind`` is 'wrench' or 'geometry'."""

    __slots__ = ("kind", "topic", "timestamp", "msg")

    def __init__(self, kind, topic, timestamp, msg):
        self.kind, self.topic, self.timestamp, self.msg = kind, topic, timestamp, msg


def _pick(connections, msgtype: str, topic: str, path, *, required: bool):
    """The topic of ``msgtype`` to replay: ``topic`` if given, else the only one."""
    topics = sorted({c.topic for c in connections if c.msgtype == msgtype})
    if topic:
        if topic not in topics:
            have = ", ".join(f"{c.topic} ({c.msgtype})" for c in connections) or "none"
            raise ValueError(f"{path}: no {msgtype} topic '{topic}' (topics: {have})")
        return topic
    if len(topics) > 1:
        raise ValueError(
            f"{path}: several {msgtype} topics ({', '.join(topics)}); name the one to replay"
        )
    if not topics and required:
        have = ", ".join(f"{c.topic} ({c.msgtype})" for c in connections) or "none"
        raise ValueError(f"{path}: no {msgtype} topic to replay (topics: {have})")
    return topics[0] if topics else None


def read_replay(path, *, wrench_topic: str = "", geometry_topic: str = "") -> list:
    """The wrenches and geometries of a rosbag2 folder, in bag (receive-time) order.

    ``wrench_topic`` / ``geometry_topic`` name the topics; empty: the bag's only topic of
    that type (geometry is optional).  Returns a list of :class:`ReplayItem` with rclpy
    messages.  Raises ``ValueError`` naming the file for a bag that cannot be read (also a
    corrupt or truncated one, found while reading its messages), has no wrench topic, or
    more than one of a type when none was named.
    """
    reason = missing_rosbags()
    if reason is not None:
        raise ValueError(reason)
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader

    path = Path(path)
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises its own ReaderError, and OSError
        raise ValueError(f"cannot read bag {path}: {exc}") from exc
    try:
        conns = reader.connections
        w_topic = _pick(conns, WRENCH_TYPE, wrench_topic, path, required=True)
        g_topic = _pick(conns, GEOMETRY_TYPE, geometry_topic, path, required=False)
        wanted = [
            c
            for c in conns
            if (c.topic, c.msgtype) in ((w_topic, WRENCH_TYPE), (g_topic, GEOMETRY_TYPE))
        ]
        items = []
        try:
            for conn, timestamp, raw in reader.messages(connections=wanted):
                kind = "wrench" if conn.msgtype == WRENCH_TYPE else "geometry"
                try:
                    msg = deserialize_message(bytes(raw), _python_type(conn.msgtype))
                except Exception as exc:
                    raise _BadMessage(
                        f"{path}: message at {timestamp} ns on {conn.topic} "
                        f"cannot be read as {conn.msgtype}: {exc}"
                    ) from exc
                items.append(ReplayItem(kind, conn.topic, int(timestamp), msg))
        except _BadMessage:
            raise
        except Exception as exc:
            # ReaderError, sqlite3.DatabaseError, or whatever its parser hits (OverflowError)
            raise ValueError(
                f"cannot read bag {path}: corrupt or truncated after {len(items)} messages: {exc!r}"
            ) from exc
        expected = sum(c.msgcount for c in wanted)
        if len(items) != expected:  # e.g. rows whose topic is gone: rosbags skips them
            raise ValueError(
                f"cannot read bag {path}: its metadata lists {expected} "
                f"messages on {', '.join(sorted({c.topic for c in wanted}))}, "
                f"only {len(items)} could be read (corrupt or truncated)"
            )
    finally:
        try:
            reader.close()
        except Exception:  # noqa: BLE001 -- the error above (or the items) is what counts
            pass
    return items


class _BadMessage(ValueError):
    """A message of a readable bag that rclpy cannot deserialize (its own message)."""


class BagRecorder:
    """Writes messages to a new rosbag2 folder (``storage`` mcap or sqlite3).

    ``write(topic, msg, timestamp_ns)`` serializes with rclpy; a topic is added on its
    first message with its type taken from the message.  ``close`` finishes the file
    (metadata.yaml); a bag that is not closed is not readable.  A folder that cannot be
    made (it exists, an unwritable place) raises ``ValueError`` naming it.
    """

    def __init__(self, path, storage: str = "mcap"):
        reason = missing_rosbags()
        if reason is not None:
            raise ValueError(reason)
        from rosbags.rosbag2 import StoragePlugin, Writer

        if storage not in STORAGES:
            raise ValueError(f"bag storage '{storage}' is not one of {', '.join(STORAGES)}")
        self.path = Path(path)
        if self.path.exists():
            raise ValueError(f"bag {self.path} exists already (rosbag2 will not overwrite)")
        self._store = typestore()
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=plugin)
            self._writer.open()
        except Exception as exc:
            raise ValueError(f"cannot record bag {self.path}: {exc}") from exc
        self._connections = {}
        self.counts = {}
        self.closed = False

    def write(self, topic: str, msg, timestamp_ns: int) -> None:
        """Add ``msg`` (an rclpy message) on ``topic`` at ``timestamp_ns``."""
        from rclpy.serialization import serialize_message

        self.write_serialized(topic, _msgtype(msg), serialize_message(msg), timestamp_ns)

    def write_serialized(self, topic: str, msgtype: str, data: bytes, timestamp_ns: int) -> None:
        """Add a message already serialized (CDR, as ``publish`` of bytes takes it): the
        load generator serializes each command once, publishes and records the bytes."""
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self._store)
            self._connections[topic] = conn
            self.counts[topic] = 0
        self._writer.write(conn, int(timestamp_ns), data)
        self.counts[topic] += 1

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.close()


def _msgtype(msg) -> str:
    """``pkg/msg/Name`` of an rclpy message."""
    module = type(msg).__module__.split(".")  # e.g. geometry_msgs.msg._wrench_stamped
    return f"{module[0]}/msg/{type(msg).__name__}"

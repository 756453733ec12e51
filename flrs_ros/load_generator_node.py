"""load_generator_node: send a wrench sequence to the solver and report every answer.

Replaces the seed's ``cfaload``.  Sequences (parameter ``sequence``):

* ``planar`` (default) -- the seed's 72 planar wrenches ``Q = (cos t, sin t, 0, 0, 0, 0)``,
  ``t = i pi / 36``, ``i = 1..72``;
* ``random`` -- ``count`` spatial wrenches, each element uniform in [-1, 1] (``seed``);
* ``csv`` -- one wrench ``fx, fy, fz, tx, ty, tz`` per row of ``csv_path``;
* ``bag`` -- the WrenchStamped messages of a rosbag2 folder (``bag_path``; sqlite3 or
  MCAP) in their recorded order, and its ContactGeometry messages, each published on
  ``contact_geometry`` (latched) before the first wrench that followed it in the bag.
  Topics: ``bag_wrench_topic`` / ``bag_geometry_topic``, empty for the bag's only topic
  of that type.  Commands go out at ``rate`` with new unique stamps and ``frame_id``
  (answers are matched by stamp); the bag's own stamps and timing are not kept.  The
  geometries before the first wrench go out before the first command; a geometry change
  later in the bag is published just before its wrench, and the solver may still answer
  that one wrench with the previous geometry (two topics, no ordering between them).

``record`` names a new rosbag2 folder (``record_storage``: mcap or sqlite3) that gets
every command sent (``wrench``), every geometry replayed and every ``contact_forces``
message received, stamped with the time they were sent or received; in service mode the
requests and results are recorded under the same two topic names, so a recording replays
in either mode.  Bags need the ``rosbags`` package (``pip install 'flrs_ros[bags]'``).

``mode: topic`` publishes ``wrench`` (WrenchStamped) at ``rate`` Hz and matches each
``contact_forces`` answer to its command by ``command_stamp`` (stamps are unique);
``mode: service`` calls ``solve`` at ``rate`` Hz.  A command that was never answered
is *superseded* when a later command was answered (the solver's timer answers only the
latest command) and *lost* otherwise, or when it falls in a *gap*: answered commands
more than ``gap_timeout`` s apart with unanswered ones between (the solver was stopped
or restarted).  The summary reports the gaps and whether answers resumed.

When done (sequence x ``repeat`` sent, or ``duration`` s elapsed, then up to
``answer_timeout`` s for trailing answers) it writes a CSV (``output``, default
``results/load_<time>.csv`` in the working directory) and, when matplotlib is installed
and ``plot`` is true, a PNG of the same name beside it (latency histogram, force of each
contact and status of each command over time), prints a summary table that says where
both went, and exits:
0 if the solver answered, 1 if it never answered, 2 if no solver was found or the
parameters were bad.  A recording that fails during the run (disk full) is logged once,
stopped and closed; the run goes on, and the summary's ``recorded`` row says that it
failed and why.  Like a CSV that cannot be written, it does not change the exit code,
which says how the solver answered.  Stopped by SIGINT or SIGTERM it summarizes what it sent (same
exit codes); stopped before its first command it exits 0.
"""

from __future__ import annotations

import csv
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from flrs_interfaces.msg import ContactForces, ContactGeometry
from flrs_interfaces.srv import SolveGrasp
from geometry_msgs.msg import WrenchStamped
from lifecycle_msgs.msg import State
from lifecycle_msgs.srv import GetState
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rclpy.task import Future

from . import bags, qos
from . import conversions as conv
from .node_base import NodeBase, Param, declare_parameters, defaults, quiet_pub, quiet_sub, run

__all__ = [
    "LoadGeneratorNode",
    "main",
    "planar_wrenches",
    "random_wrenches",
    "read_wrench_csv",
    "replay_sequence",
    "load_sequence",
    "summarize",
    "percentile",
]

EXIT_OK, EXIT_NO_ANSWER, EXIT_SETUP = 0, 1, 2
#: Errors of the constructor that are bad parameters or input files (exit EXIT_SETUP).
SETUP_ERRORS = (ValueError, OSError)

#: Commands and answers: reliable, and deep enough that neither the writer's nor the
#: reader's history overflows at 1 kHz while the other side is briefly descheduled (with a
#: depth of 10 a 10 ms stall of either process drops samples, and a reliable Fast DDS
#: writer whose history is full of unacknowledged samples delays the next publish).
#: ``qos_depth`` overrides the depth of both.
COMMAND_QOS = qos.reliable(1000)
ANSWER_QOS = qos.reliable(1000)
#: Replayed geometry: latched depth 1, as the solver subscribes to it.
GEOMETRY_QOS = qos.reliable(1, latched=True)


# --------------------------------------------------------------------------------------
# Wrench sequences (plain numpy)
# --------------------------------------------------------------------------------------


def planar_wrenches(n: int = 72) -> np.ndarray:
    """The seed's planar sequence ``(cos t, sin t, 0, 0, 0, 0)``, ``t = i 2 pi / n``, i=1..n.

    With the default n = 72 this is ``t = i pi / 36`` [N, N m], shape (n, 6).
    """
    t = np.arange(1, n + 1) * (2.0 * np.pi / n)
    q = np.zeros((n, 6))
    q[:, 0] = np.cos(t)
    q[:, 1] = np.sin(t)
    return q


def random_wrenches(count: int, seed: int = 0) -> np.ndarray:
    """``count`` spatial wrenches, each element uniform in [-1, 1], reproducible by seed."""
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(count, 6))


def read_wrench_csv(path) -> np.ndarray:
    """Wrenches from a CSV file, one ``fx, fy, fz, tx, ty, tz`` row each.

    Blank lines, ``#`` comments and one leading header row are skipped.  Raises
    ``ValueError`` naming the file and line for anything else.
    """
    rows = []
    with open(path, newline="", encoding="utf-8") as fh:
        for lineno, row in enumerate(csv.reader(fh), start=1):
            cells = [c.strip() for c in row]
            if not cells or not any(cells) or cells[0].startswith("#"):
                continue
            try:
                values = [float(c) for c in cells if c != ""]
            except ValueError:
                if not rows and lineno == 1:
                    continue  # header row
                raise ValueError(f"{path}:{lineno}: expected 6 numbers, got {row!r}") from None
            if len(values) != 6 or not all(math.isfinite(v) for v in values):
                raise ValueError(f"{path}:{lineno}: expected 6 finite numbers, got {row!r}")
            rows.append(values)
    if not rows:
        raise ValueError(f"{path}: no wrenches found")
    return np.array(rows, dtype=np.float64)


def replay_sequence(items, path="bag") -> tuple:
    """``(wrenches (n, 6), {k: [ContactGeometry, ...]})`` from :func:`bags.read_replay`
    items: the wrenches in bag order, and the geometries that came before wrench ``k``
    (geometries after the last wrench are not replayed).  Raises ``ValueError`` for a bag
    without wrenches or with a non-finite one."""
    rows, before, waiting = [], {}, []
    for item in items:
        if item.kind == "geometry":
            waiting.append(item.msg)
            continue
        f, t = item.msg.wrench.force, item.msg.wrench.torque
        q = np.array([f.x, f.y, f.z, t.x, t.y, t.z], dtype=np.float64)
        if not np.all(np.isfinite(q)):
            raise ValueError(
                f"{path}: wrench {len(rows)} (at {item.timestamp} ns) is not finite: {q.tolist()}"
            )
        if waiting:
            before[len(rows)] = waiting
            waiting = []
        rows.append(q)
    if not rows:
        raise ValueError(f"{path}: no wrenches to replay")
    return np.array(rows, dtype=np.float64), before


def _stamped(wrench, stamp_ns: int, frame_id: str) -> WrenchStamped:
    msg = WrenchStamped()
    conv.set_time(msg.header.stamp, stamp_ns)
    msg.header.frame_id = frame_id
    msg.wrench = wrench
    return msg


def percentile(values, q: float) -> float:
    """``np.percentile`` that returns NaN for no values."""
    return float(np.percentile(values, q)) if len(values) else float("nan")


# --------------------------------------------------------------------------------------
# Records and summary
# --------------------------------------------------------------------------------------


@dataclass(slots=True, eq=False)
class _Record:
    """One command sent (index in the run, index in the sequence, wrench, header stamp
    [ns], ``perf_counter`` time sent [s]) and its answer, which :meth:`fill` writes."""

    index: int
    seq_index: int
    wrench: np.ndarray
    stamp_ns: int
    sent: float
    received: float | None = None
    status: int | None = None
    converged: bool = False
    method: str = ""
    iterations: int = 0
    solve_time: float = math.nan
    residual: float = math.nan
    force_norm: float = math.nan
    _flat: list | None = None
    message: str = ""
    outcome: str = "lost"
    solved_ns: int = 0

    @property
    def forces(self):
        """(m, 3) contact forces of the answer [N], or None (built on demand: the 1 kHz
        answer callback only keeps the numbers)."""
        if self._flat is None:
            return None
        return np.array(self._flat, dtype=np.float64).reshape(-1, 3)

    def fill(self, msg: ContactForces, received: float) -> None:
        self.received = received
        self.status = int(msg.status)
        self.converged = bool(msg.converged)
        self.method = msg.method
        self.iterations = int(msg.iterations)
        self.solve_time = float(msg.solve_time)
        self.residual = float(msg.residual)
        self.force_norm = float(msg.force_norm)
        self._flat = [c for f in msg.forces for c in (f.x, f.y, f.z)]
        st = msg.header.stamp
        self.solved_ns = st.sec * 1_000_000_000 + st.nanosec
        self.message = msg.message
        self.outcome = "answered"

    @property
    def latency(self) -> float:
        return float("nan") if self.received is None else self.received - self.sent


def classify(records, gap_s: float | None = None) -> list:
    """Mark each unanswered record ``superseded`` or ``lost``; return the gaps.

    An unanswered command is *superseded* when a later command was answered soon enough
    (the solver's timer answers only the latest command), and *lost* when no later
    command was answered, or when it falls in a *gap*: a stretch of unanswered commands
    between two answered ones sent more than ``gap_s`` apart (the solver was away, e.g.
    restarted).  Returns the gaps as ``(first_index, last_index, seconds)``, in order.
    """
    later_answered = False
    for r in reversed(records):
        if r.received is not None:
            later_answered = True
        else:
            r.outcome = "superseded" if later_answered else "lost"
    gaps = []
    if gap_s is None or not records:
        return gaps
    prev_i, prev_t = -1, records[0].sent
    for i, r in enumerate(records):
        if r.received is None:
            continue
        if i > prev_i + 1 and r.sent - prev_t > gap_s:
            for k in range(prev_i + 1, i):
                records[k].outcome = "lost"
            gaps.append((prev_i + 1, i - 1, r.sent - prev_t))
        prev_i, prev_t = i, r.sent
    return gaps


def summarize(records, gaps=()) -> dict:
    """Summary figures of a run (see the module docstring); ``gaps`` from :func:`classify`."""
    answered = [r for r in records if r.received is not None]
    last_gap_end = gaps[-1][1] if gaps else -1
    lat = np.array([r.latency for r in answered]) * 1e3
    iters = np.array([r.iterations for r in answered])
    norms = np.array([r.force_norm for r in answered if r.converged])
    return {
        "sent": len(records),
        "answered": len(answered),
        "unanswered": len(records) - len(answered),
        "superseded": sum(r.outcome == "superseded" for r in records),
        "lost": sum(r.outcome == "lost" for r in records),
        "converged": sum(r.converged for r in answered),
        "iterations_mean": float(iters.mean()) if iters.size else float("nan"),
        "iterations_max": int(iters.max()) if iters.size else 0,
        "force_norm_mean": float(norms.mean()) if norms.size else float("nan"),
        "solve_time_mean_ms": float(np.mean([r.solve_time for r in answered]) * 1e3)
        if answered
        else float("nan"),
        "latency_p50_ms": percentile(lat, 50),
        "latency_p99_ms": percentile(lat, 99),
        "latency_max_ms": float(lat.max()) if lat.size else float("nan"),
        "gaps": len(gaps),
        "longest_gap_s": max((g[2] for g in gaps), default=0.0),
        "gap_commands": sum(g[1] - g[0] + 1 for g in gaps),
        "recovered": bool(gaps)
        and any(r.received is not None for r in records[last_gap_end + 1 :]),
    }


def format_summary(s: dict, *, title: str, csv_path, extra=()) -> str:
    rows = [
        ("sent", f"{s['sent']}"),
        ("answered", f"{s['answered']} of {s['sent']}"),
        ("unanswered", f"{s['unanswered']}"),
        ("  superseded", f"{s['superseded']}"),
        ("  lost", f"{s['lost']}"),
        ("converged", f"{s['converged']} of {s['sent']}"),
        ("iterations", f"mean {s['iterations_mean']:.2f}  max {s['iterations_max']}"),
        ("norm of F", f"mean {s['force_norm_mean']:.6g} N (converged answers)"),
        ("solver time", f"mean {s['solve_time_mean_ms']:.4f} ms"),
        (
            "latency",
            f"p50 {s['latency_p50_ms']:.3f} ms  p99 {s['latency_p99_ms']:.3f} ms  "
            f"max {s['latency_max_ms']:.3f} ms",
        ),
        (
            "gaps",
            "none"
            if not s.get("gaps")
            else f"{s['gaps']} (longest {s['longest_gap_s']:.3f} s, "
            f"{s['gap_commands']} commands lost in gaps; "
            f"answers {'resumed' if s['recovered'] else 'did not resume'})",
        ),
        ("csv", str(csv_path)),
        *extra,
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join([title, "-" * len(title)] + [f"{k:<{width}}  {v}" for k, v in rows])


def write_csv(path: Path, records) -> None:
    m = max((len(r._flat) // 3 for r in records if r._flat is not None), default=0)
    head = [
        "index",
        "sequence_index",
        "stamp_ns",
        "fx",
        "fy",
        "fz",
        "tx",
        "ty",
        "tz",
        "outcome",
        "status",
        "status_name",
        "converged",
        "method",
        "iterations",
        "solve_time_s",
        "latency_s",
        "solved_ns",
        "force_norm",
        "residual",
        "message",
    ]
    head += [f"f{j}_{a}" for j in range(m) for a in "xyz"]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        out = csv.writer(fh)
        out.writerow(head)
        for r in records:
            row = [
                r.index,
                r.seq_index,
                r.stamp_ns,
                *(f"{x:.17g}" for x in r.wrench),
                r.outcome,
                "" if r.status is None else r.status,
                "" if r.status is None else conv.status_name(r.status),
                int(r.converged),
                r.method,
                r.iterations,
                f"{r.solve_time:.9g}",
                f"{r.latency:.9g}",
                r.solved_ns,
                f"{r.force_norm:.17g}",
                f"{r.residual:.6g}",
                r.message,
            ]
            f = r._flat or ()
            row += [f"{x:.17g}" for x in f] + [""] * (3 * m - len(f))
            out.writerow(row)


def load_sequence(p: dict) -> tuple:
    """The wrenches (k, 6) of the ``sequence`` parameter and, for a bag, the geometries to
    publish before each (``{sequence index: [ContactGeometry, ...]}``; else empty)."""
    sequence = p["sequence"]
    if sequence == "planar":
        return planar_wrenches(), {}
    if sequence == "random":
        return random_wrenches(p["count"], p["seed"]), {}
    if sequence == "csv":
        if not p["csv_path"]:
            raise ValueError("sequence 'csv' needs the csv_path parameter")
        return read_wrench_csv(p["csv_path"]), {}
    if sequence == "bag":
        if not p["bag_path"]:
            raise ValueError("sequence 'bag' needs the bag_path parameter")
        replay = bags.read_replay(
            p["bag_path"],
            wrench_topic=p["bag_wrench_topic"],
            geometry_topic=p["bag_geometry_topic"],
        )
        return replay_sequence(replay, p["bag_path"])
    raise ValueError(f"sequence '{sequence}' is not one of planar, random, csv, bag")


# --------------------------------------------------------------------------------------
# Node
# --------------------------------------------------------------------------------------

#: Seconds between the "still waiting for the solver" lines.
PROGRESS_EVERY = 5.0


#: The parameters; all read only (a run's settings are fixed when it starts).
PARAMETERS = tuple(
    p._replace(read_only=True)
    for p in (
        Param("rate", 100.0, "Command rate [Hz]", range=(0.1, 100000.0)),
        Param(
            "sequence",
            "planar",
            "planar (seed's 72), random, csv or bag",
            constraints="one of: planar, random, csv, bag",
        ),
        Param("count", 72, "Number of random wrenches", range=(1, 100000000)),
        Param("seed", 0, "Random seed", range=(0, 2**31 - 1)),
        Param("csv_path", "", "CSV with one wrench fx,fy,fz,tx,ty,tz per row (sequence: csv)"),
        Param(
            "mode",
            "topic",
            "topic (publish wrench, read contact_forces) or service (call solve)",
            constraints="one of: topic, service",
        ),
        Param("repeat", 1, "Send the sequence this many times", range=(1, 1000000)),
        Param(
            "duration",
            0.0,
            "If > 0: cycle the sequence for this long [s] (overrides repeat)",
            range=(0.0, 86400.0),
        ),
        Param("output", "", "Result CSV path; empty: results/load_<time>.csv in the cwd"),
        Param("frame_id", "", "frame_id of the wrench commands (empty: the geometry frame)"),
        Param("method", "", "Service mode: solver method (empty: the solver's parameter)"),
        Param(
            "discovery_timeout",
            600.0,
            "Give up if no solver is found within this time [s]",
            range=(0.1, 3600.0),
        ),
        Param(
            "answer_timeout",
            2.0,
            "Wait this long for trailing answers after the last command [s]",
            range=(0.0, 3600.0),
        ),
        Param(
            "start_delay",
            0.2,
            "Pause between discovery and the first command [s]",
            range=(0.0, 60.0),
        ),
        Param(
            "qos_depth",
            1000,
            "History depth of the reliable wrench publisher and the contact_forces subscription",
            range=(1, 100000),
        ),
        Param(
            "gap_timeout",
            0.5,
            "Unanswered commands between two answered ones sent more than this apart [s] are "
            "lost in a gap (solver away), not superseded; keep it above the solver's publish "
            "period",
            range=(0.001, 3600.0),
        ),
        Param("bag_path", "", "rosbag2 folder to replay (sequence: bag; sqlite3 or MCAP)"),
        Param(
            "bag_wrench_topic", "", "WrenchStamped topic of the bag to replay (empty: its only one)"
        ),
        Param(
            "bag_geometry_topic",
            "",
            "ContactGeometry topic of the bag to replay (empty: its only one, if any)",
        ),
        Param(
            "record",
            "",
            "New rosbag2 folder for the commands, geometries and answers (empty: no recording)",
        ),
        Param(
            "record_storage",
            "mcap",
            "Storage of the recording",
            constraints="one of: " + ", ".join(bags.STORAGES),
        ),
        Param(
            "plot",
            True,
            "Also write a PNG beside the CSV (latency histogram, forces and status "
            "over time) when matplotlib is installed",
        ),
    )
)
#: Built-in defaults by name (the table's).
DEFAULTS = defaults(PARAMETERS)


class LoadGeneratorNode(NodeBase, Node):
    """Sends wrench commands, records answers; ``done`` and ``exit_code`` when finished."""

    def __init__(self, node_name: str = "load_generator_node", **kwargs):
        super().__init__(node_name, **kwargs)
        p = self.p = declare_parameters(self, PARAMETERS, "load_generator_node")
        self._init_state()
        if p["mode"] not in ("topic", "service"):
            raise ValueError(f"mode '{p['mode']}' is not one of topic, service")
        self.wrenches, self._geometry_before = load_sequence(p)
        if p["record_storage"] not in bags.STORAGES:
            raise ValueError(
                f"record_storage '{p['record_storage']}' is not one of " + ", ".join(bags.STORAGES)
            )
        self.total = None if p["duration"] > 0.0 else len(self.wrenches) * p["repeat"]
        self._rows = self.wrenches.tolist()  # Python floats for the 1 kHz send path
        self._msg = WrenchStamped()  # reused: publish() serializes it at once
        self._msg.header.frame_id = p["frame_id"]
        self._clock = self.get_clock()
        self.finished = Future()
        out = p["output"] or os.path.join(
            "results", time.strftime("load_%Y%m%d-%H%M%S.csv", time.localtime())
        )
        self.output_path = Path(out).resolve()
        self._create_endpoints(p)
        if p["record"]:  # last: a bad parameter above must not leave an empty bag behind
            self.recorder = bags.BagRecorder(p["record"], p["record_storage"])
            self._recording = True
        self._t_created = time.perf_counter()
        self._next_note = self._t_created + PROGRESS_EVERY
        self._discovery_timer = self.create_timer(0.05, self._on_discovery)
        self.get_logger().info(
            f"waiting for the solver ({p['mode']} mode, up to {p['discovery_timeout']:g} s)"
        )

    def _init_state(self) -> None:
        """The run's state before discovery: nothing sent, nothing received."""
        self.done = False
        self.exit_code = EXIT_OK
        self.summary = None
        self.records = []
        self.output_path = None
        self.duplicates = 0
        self.gaps = []
        self._pending = {}
        self._futures = {}
        self._last_stamp_ns = 0
        self._geometry_before = {}  # sequence index -> ContactGeometry messages (bag)
        self.geometries_sent = 0
        self.recorder = None
        self._recording = False  # a recorder that has not failed
        self.recording_error = None  # why the recording stopped (repr of the error)
        self._geometry_pub = None
        self._first_geometry_sent = False
        self._geometry_now = None  # the latest geometry replayed (service requests)
        self._t_start = None
        self._t_last_send = None
        self._sent = 0
        self._send_timer = None
        self._lifecycle_clients = {}  # get_state service name -> client
        self._lifecycle_pending = None  # (service name, future) of the query in flight
        self._lifecycle_said = {}  # get_state service name -> last state label logged

    def _create_endpoints(self, p: dict) -> None:
        """Topic mode: the wrench publisher and the contact_forces subscription; service
        mode: the solve client.  A replayed bag with geometries in topic mode: the latched
        contact_geometry publisher."""
        if p["mode"] == "topic":
            # No QoS event handlers: rclpy's executor visits each one on every wake-up,
            # which costs more than a command at 1 kHz (see node_base.quiet_pub).
            self._pub = self.create_publisher(
                WrenchStamped,
                "wrench",
                qos.with_depth(COMMAND_QOS, p["qos_depth"]),
                event_callbacks=quiet_pub(),
            )
            self._sub = self.create_subscription(
                ContactForces,
                "contact_forces",
                self._on_answer,
                qos.with_depth(ANSWER_QOS, p["qos_depth"]),
                event_callbacks=quiet_sub(),
            )
            self._client = None
        else:
            self._pub = self._sub = None
            self._client = self.create_client(SolveGrasp, "solve", qos_profile=qos.SOLVE_SERVICE)
        if self._geometry_before and self._client is None:
            self._geometry_pub = self.create_publisher(
                ContactGeometry, "contact_geometry", GEOMETRY_QOS
            )
        self._geometry_topic = self.resolve_topic_name("contact_geometry")
        self._wrench_topic = self.resolve_topic_name("wrench")
        self._forces_topic = self.resolve_topic_name("contact_forces")

    # discovery ---------------------------------------------------------------------------

    def _solver_present(self) -> bool:
        if self._geometry_pub is not None and self._geometry_pub.get_subscription_count() == 0:
            return False
        if self._client is not None:
            return self._client.service_is_ready()
        return self._pub.get_subscription_count() > 0 and self._sub.get_publisher_count() > 0

    def _solver_nodes(self) -> list:
        """(namespace, name) of the nodes that would answer this run: the publishers of
        ``contact_forces`` (topic mode), or the nodes offering ``solve`` (service mode)."""
        if self._client is None:
            infos = self.get_publishers_info_by_topic(self.resolve_topic_name("contact_forces"))
            return sorted({(i.node_namespace, i.node_name) for i in infos})
        wanted = self.resolve_service_name("solve")
        found = []
        for name, namespace in self.get_node_names_and_namespaces():
            try:
                services = self.get_service_names_and_types_by_node(name, namespace)
            except Exception:  # noqa: BLE001 (the node left the graph meanwhile)
                continue
            if any(service == wanted for service, _ in services):
                found.append((namespace, name))
        return found

    def _solver_active(self) -> bool:
        """True when every solver found is a lifecycle node in the active state, or not a
        lifecycle node at all (no ``get_state`` service).  A configured but inactive
        ``solver_node`` (``autostart:=false``) already has its topics and service, and
        would leave every command unanswered: wait for its activation, and say so."""
        if self._lifecycle_pending is not None:
            service, future = self._lifecycle_pending
            if not future.done():
                return False
            self._lifecycle_pending = None
            state = future.result().current_state if future.result() is not None else None
            if state is not None and state.id == State.PRIMARY_STATE_ACTIVE:
                self._lifecycle_said[service] = "active"
                return self._solver_active()  # the next solver, if there are several
            label = state.label if state is not None else "unknown"
            if self._lifecycle_said.get(service) != label:
                self._lifecycle_said[service] = label
                node = service[: -len("/get_state")]
                self.get_logger().info(
                    f"solver '{node}' is {label}: waiting for its activation (by a "
                    f"lifecycle manager, or `ros2 lifecycle set {node} activate`)"
                )
            return False
        services = {name for name, _ in self.get_service_names_and_types()}
        for namespace, name in self._solver_nodes():
            service = f"{namespace.rstrip('/')}/{name}/get_state"
            if service not in services:
                continue  # not a managed node: it answers once its endpoints exist
            if self._lifecycle_said.get(service) == "active":
                continue
            client = self._lifecycle_clients.get(service)
            if client is None:
                client = self._lifecycle_clients[service] = self.create_client(GetState, service)
            if not client.service_is_ready():
                return False
            self._lifecycle_pending = (service, client.call_async(GetState.Request()))
            return False
        return True

    def _geometry_taken(self, waited: float) -> bool:
        """Topic mode with a replayed geometry: publish the first one once, then True when
        every subscriber has acknowledged it (it is then in the solver's queue; start_delay
        follows).  True at once when there is none."""
        if self._geometry_pub is None:
            return True
        if not self._first_geometry_sent:
            self._first_geometry_sent = True
            self._send_geometry(0)
            self.get_logger().info(f"solver found after {waited:.2f} s; geometry sent")
        return self._geometry_pub.wait_for_all_acked(Duration(nanoseconds=0))

    def _send_geometry(self, k: int) -> None:
        """The bag's geometries that came before wrench ``k``, stamped now: published in
        topic mode (service mode puts them in the requests), and recorded."""
        for msg in self._geometry_before.get(k, ()):
            conv.set_time(msg.header.stamp, self._clock.now().nanoseconds)
            if self._geometry_pub is not None:
                self._geometry_pub.publish(msg)
            self.geometries_sent += 1
            self._geometry_now = msg
            if self._recording:
                self._record(self._geometry_topic, msg, self._clock.now().nanoseconds)

    def _on_discovery(self) -> None:
        waited = time.perf_counter() - self._t_created
        if (
            self._t_start is None
            and self._solver_present()
            and self._solver_active()
            and self._geometry_taken(waited)
        ):
            self._t_start = time.perf_counter() + self.p["start_delay"]
            self.get_logger().info(f"solver found after {waited:.2f} s")
        if self._t_start is not None:
            if time.perf_counter() >= self._t_start:
                self._discovery_timer.cancel()
                self._t_start = time.perf_counter()
                period = 1.0 / self.p["rate"]
                self._send_timer = self.create_timer(period, self._on_send)
                self._on_send()
            return
        now = time.perf_counter()
        if now >= self._next_note and waited <= self.p["discovery_timeout"]:
            self._next_note = now + PROGRESS_EVERY
            self.get_logger().info(
                f"still waiting for the solver ({waited:.0f} s of up to "
                f"{self.p['discovery_timeout']:g} s; the first start after an install "
                "compiles its kernels, four to five minutes on two cores)"
            )
        if waited > self.p["discovery_timeout"]:
            what = (
                "service 'solve'"
                if self._client is not None
                else "a subscriber on 'wrench' and a publisher on 'contact_forces'"
            )
            self.get_logger().error(
                f"giving up: no solver found within {self.p['discovery_timeout']:g} s "
                f"(parameter discovery_timeout): expected {what} "
                f"(namespace '{self.get_namespace()}'). Is solver_node running with the same "
                "ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE?"
            )
            self._discovery_timer.cancel()
            self.exit_code = EXIT_SETUP
            self.done = True
            self.finished.set_result(self.exit_code)

    # sending -----------------------------------------------------------------------------

    def _finished_sending(self, now: float) -> bool:
        if self.total is not None:
            return self._sent >= self.total
        return now - self._t_start >= self.p["duration"]

    def _on_send(self) -> None:
        now = time.perf_counter()
        if self._t_last_send is not None and self._finished_sending(now):
            self._drain(now)
            return
        # Catch up with the schedule (timer jitter), at most a few commands per tick.
        due = int((now - self._t_start) * self.p["rate"]) + 1
        for _ in range(min(max(due - self._sent, 0), 10)):
            if self._finished_sending(time.perf_counter()):
                break
            self._send_one()

    def _unique_stamp_ns(self) -> int:
        ns = max(self._clock.now().nanoseconds, self._last_stamp_ns + 1)
        self._last_stamp_ns = ns
        return ns

    def _send_one(self) -> None:
        i = self._sent
        k = i % len(self.wrenches)
        q = self.wrenches[k]
        if k in self._geometry_before and (k or i or self._client is not None):
            self._send_geometry(k)  # (k = 0 of the first round went out at discovery)
        stamp_ns = self._unique_stamp_ns()
        if self._client is None:
            msg = self._msg
            conv.set_time(msg.header.stamp, stamp_ns)
            f, t = msg.wrench.force, msg.wrench.torque
            f.x, f.y, f.z, t.x, t.y, t.z = self._rows[k]
            rec = _Record(i, k, q, stamp_ns, time.perf_counter())
            self._pending[stamp_ns] = rec
            self.records.append(rec)
            if not self._recording:
                self._pub.publish(msg)
            else:  # serialized once: published and recorded as the same bytes
                data = serialize_message(msg)
                self._pub.publish(data)
                self._record(self._wrench_topic, None, stamp_ns, data=data)
        else:
            req = SolveGrasp.Request()
            req.wrench = conv.array_to_wrench(q)
            if self._geometry_now is not None:
                req.geometry = self._geometry_now
            else:
                req.geometry.header.frame_id = self.p["frame_id"]
            req.method = self.p["method"]
            rec = _Record(i, k, q, stamp_ns, time.perf_counter())
            self.records.append(rec)
            if self._recording:
                self._record(
                    self._wrench_topic, _stamped(req.wrench, stamp_ns, self.p["frame_id"]), stamp_ns
                )
            future = self._client.call_async(req)
            self._futures[i] = future
            future.add_done_callback(lambda f, r=rec: self._on_response(r, f))
        self._sent += 1
        self._t_last_send = time.perf_counter()

    # recording ---------------------------------------------------------------------------

    def _record(self, topic: str, msg, stamp_ns: int, *, data: bytes | None = None) -> None:
        """Add one message to the recording (``data``: a command already serialized).  A
        writer error (disk full, say) ends the recording, not the run: see
        :meth:`_recording_failed`."""
        try:
            if data is None:
                self.recorder.write(topic, msg, stamp_ns)
            else:
                self.recorder.write_serialized(topic, bags.WRENCH_TYPE, data, stamp_ns)
        except Exception as exc:  # noqa: BLE001 -- reported in the log and the summary
            self._recording_failed(exc)

    def _recording_failed(self, exc: Exception) -> None:
        """Stop recording after a writer error: said once in the log, the bag closed as
        far as it can be, the reason kept for the summary; the run goes on."""
        self._recording = False
        self.recording_error = repr(exc)
        counts = ", ".join(f"{n} on {t}" for t, n in sorted(self.recorder.counts.items()))
        try:
            self.recorder.close()
            closed = "closed"
        except Exception as close_exc:  # noqa: BLE001 -- the first error is the news
            closed = f"not finished either: {close_exc!r}"
        self.get_logger().error(
            f"recording to {self.recorder.path} failed, stopped recording after "
            f"{counts or 'nothing'} ({closed}); the run goes on: {exc!r}"
        )

    # answers -----------------------------------------------------------------------------

    def _on_answer(self, msg: ContactForces) -> None:
        now = time.perf_counter()
        if self._recording:
            self._record(self._forces_topic, msg, self._clock.now().nanoseconds)
        key = conv.time_to_ns(msg.command_stamp)
        if key == 0:
            return  # NO_COMMAND and similar status messages
        rec = self._pending.pop(key, None)
        if rec is None:
            self.duplicates += 1  # the timer republishes the latest answer
            return
        rec.fill(msg, now)
        if (
            self.done is False
            and self._t_last_send is not None
            and self._finished_sending(now)
            and rec is self.records[-1]
        ):
            self._finish()

    def _on_response(self, rec: _Record, future) -> None:
        now = time.perf_counter()
        self._futures.pop(rec.index, None)
        try:
            response = future.result()
        except Exception as exc:  # noqa: BLE001 -- reported as a lost command
            rec.message = f"service call failed: {exc!r}"
            return
        if response is not None:
            rec.fill(response.result, now)
            if self._recording:
                self._record(self._forces_topic, response.result, self._clock.now().nanoseconds)

    def _all_answered(self) -> bool:
        if self._client is not None:
            return not self._futures
        return bool(self.records) and self.records[-1].received is not None

    def _drain(self, now: float) -> None:
        if self._all_answered() or now - self._t_last_send >= self.p["answer_timeout"]:
            self._finish()

    # finishing ---------------------------------------------------------------------------

    def _finish(self) -> None:
        if self.done:
            return
        if self._send_timer is not None:
            self._send_timer.cancel()
        self.gaps = classify(self.records, self.p["gap_timeout"])
        self.summary = summarize(self.records, self.gaps)
        bag_note = self._close_recording()
        try:
            write_csv(self.output_path, self.records)
            where = self.output_path
        except OSError as exc:
            self.get_logger().error(f"cannot write {self.output_path}: {exc}")
            where = f"(not written: {exc})"
        png_note = self._write_png(
            title=f"{self.p['mode']} mode, sequence {self.p['sequence']}, {self.p['rate']:g} Hz"
        )
        title = (
            f"load_generator_node: {self.p['mode']} mode, sequence {self.p['sequence']}, "
            f"{self.p['rate']:g} Hz"
        )
        extra = []
        if self.p["sequence"] == "bag":
            extra.append(
                (
                    "replayed",
                    f"{self.p['bag_path']}: {len(self.wrenches)} wrenches, "
                    f"{self.geometries_sent} geometries sent",
                )
            )
        if bag_note is not None:
            extra.append(("recorded", bag_note))
        if png_note is not None:
            extra.append(("png", png_note))
        print(format_summary(self.summary, title=title, csv_path=where, extra=extra), flush=True)
        self.exit_code = EXIT_OK if self.summary["answered"] > 0 else EXIT_NO_ANSWER
        if self.exit_code != EXIT_OK:
            self.get_logger().error("the solver never answered")
        self.done = True
        if not self.finished.done():
            self.finished.set_result(self.exit_code)

    def finish(self) -> None:
        """Stop early (e.g. on Ctrl-C): classify, write the CSV and print the summary."""
        self._finish()

    def _write_png(self, title: str) -> str | None:
        """The run's picture beside the CSV; what to say about it (None: not asked for)."""
        if not self.p["plot"]:
            return None
        from . import run_plot

        reason = run_plot.missing_matplotlib()
        if reason is not None:
            return f"(not drawn: {reason})"
        path = self.output_path.with_suffix(".png")
        t0 = self.records[0].sent if self.records else 0.0
        try:
            run_plot.write_run_png(
                path,
                sent_s=[r.sent - t0 for r in self.records],
                latency_ms=[r.latency * 1e3 for r in self.records],
                status=[-1 if r.status is None else r.status for r in self.records],
                forces=[r.forces for r in self.records],
                status_names={
                    r.status: conv.status_name(r.status)
                    for r in self.records
                    if r.status is not None
                },
                title=f"load_generator_node: {title}",
            )
        except Exception as exc:  # noqa: BLE001 -- a picture must not fail the run
            self.get_logger().error(f"cannot draw {path}: {exc!r}")
            return f"(not drawn: {exc!r})"
        return str(path)

    def _close_recording(self) -> str | None:
        """Close the bag (readable from then on); what to say about it, or None."""
        if self.recorder is None:
            return None
        if self.recording_error is not None:
            counts = ", ".join(f"{n} on {t}" for t, n in sorted(self.recorder.counts.items()))
            return (
                f"{self.recorder.path} (recording FAILED and stopped after "
                f"{counts or 'nothing'}: {self.recording_error})"
            )
        try:
            self.recorder.close()
        except Exception as exc:  # noqa: BLE001 -- reported; the CSV is still written
            self.get_logger().error(f"cannot finish the bag {self.recorder.path}: {exc}")
            return f"{self.recorder.path} (not finished: {exc})"
        counts = ", ".join(f"{n} on {t}" for t, n in sorted(self.recorder.counts.items()))
        return f"{self.recorder.path} ({self.p['record_storage']}; {counts or 'nothing'})"

    def destroy_node(self):
        if self.recorder is not None and not self.recorder.closed:
            self._recording = False
            self._close_recording()  # a bag left open cannot be read
        return super().destroy_node()


def _stopped(node) -> int:
    """Stopped from outside (SIGINT, SIGTERM): summarize what was sent (exit code as for
    a full run).  Stopped before the first command (waiting for the solver, say), there is
    nothing to report: the user's stop is not a failure, exit 0, and say so."""
    if node is not None and node.done:
        return node.exit_code
    if node is not None and node.records:
        node.finish()
        return node.exit_code
    print("load_generator_node: stopped before any command was sent; nothing to report", flush=True)
    return EXIT_OK


def main(args=None) -> int:
    """Console entry point ``load_generator_node [--ros-args -p rate:=1000.0 ...]``
    (exit codes: the module docstring; see :func:`flrs_ros.node_base.run`)."""
    return run("load_generator_node", LoadGeneratorNode, args, SETUP_ERRORS, EXIT_SETUP, _stopped)


if __name__ == "__main__":
    raise SystemExit(main())

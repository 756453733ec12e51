"""solver_node: contact forces for the latest wrench command, at a fixed rate.

Topics (relative names, so that a namespace per hand just works):

* ``wrench`` (geometry_msgs/WrenchStamped, in; reliable, depth ``command_queue_depth``)
  -- the commanded object wrench at the origin of the geometry frame.  A non-empty
  ``frame_id`` must equal the geometry's ``frame_id`` (no tf2 here: the caller
  transforms); empty = geometry frame.
* ``contact_geometry`` (flrs_interfaces/ContactGeometry, in; transient local, depth 1).
  Until one arrives the node uses the geometry of its ``geometry.*`` parameters.
* ``contact_forces`` (flrs_interfaces/ContactForces, out) at ``publish_rate``; solved
  only when the command, the geometry or a parameter changed.  With
  ``answer_every_command`` each command is also answered as it arrives.
* ``contact_markers`` (visualization_msgs/MarkerArray, out; at most ``marker_rate``).
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, out; ``diagnostics_rate``).

Service ``solve`` (flrs_interfaces/SolveGrasp; reliable, 100 waiting requests),
independent of the stream.

A managed lifecycle node (``rclpy.lifecycle``; services ``~/change_state``,
``~/get_state``, ...): configure checks the parameters, builds the solver and creates
the endpoints, activate starts answering, deactivate stops publishing forces and keeps
the state, cleanup and shutdown destroy the endpoints.  ``autostart`` (default true)
configures and activates at start.  QoS of ``wrench``, ``contact_geometry`` and
``contact_forces`` can be overridden (``qos_overrides./<topic>.<endpoint>.<policy>``).

A rejected wrench is answered with STATUS_INVALID_INPUT, its stamp and the reason, and
is the latest command from then on; a rejected geometry is answered once the same way
and the previous geometry stays.  Warnings are throttled per kind of input and the
diagnostics keep the last reason per kind.  No published message holds NaN or inf.
Command age counts from ``header.stamp`` (see ``_command_origin``).  No exception
escapes a callback.
"""

from __future__ import annotations

import inspect
import math
import time
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from flrs_interfaces.msg import ContactForces, ContactGeometry
from flrs_interfaces.srv import SolveGrasp
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import QoSPolicyKind
from rclpy.qos_overriding_options import QoSOverridingOptions
from visualization_msgs.msg import MarkerArray

import flrs_core
from flrs_core import exact
from flrs_core.api import FLRS_OPTIONS

from . import conversions as conv
from . import diagnostics, markers, qos
from .node_base import (
    NodeBase,
    Param,
    declare_parameters,
    defaults,
    guarded,
    plain,
    quiet_pub,
    quiet_sub,
    run,
)
from .spin import exit_now, prepare_kernels, stopping

__all__ = [
    "SolverNode",
    "main",
    "DEFAULTS",
    "WRENCH_QOS",
    "GEOMETRY_QOS",
    "FORCES_QOS",
    "SERVICE_QOS",
]

#: Commands: reliable; the depth is the ``command_queue_depth`` parameter (default 100:
#: the timer answers the latest command, answer_every_command needs every one taken).
WRENCH_QOS = qos.reliable(100)
#: Geometry changes rarely: latched like a static transform.
GEOMETRY_QOS = qos.reliable(1, latched=True)
#: Outputs: reliable, 100 deep.  At a 1 kHz stream a depth of 10 covers only 10 ms: a
#: subscriber descheduled for longer loses answers (a reliable KEEP_LAST writer drops its
#: oldest unacknowledged samples) and each publish waits longer for acknowledgements.
FORCES_QOS = qos.reliable(100)
MARKER_QOS = qos.reliable(1, latched=True)
SERVICE_QOS = qos.SOLVE_SERVICE

WEIGHTINGS = ("fuzzy", "analytic")
#: Timer periods a late contact_forces tick makes up, at most (see _on_publish).
MAX_CATCH_UP = 4
THROTTLE_S = 1.0
#: A command stamped more than this [s] behind the node's clock was stamped by another
#: clock (sim time against system time, a sender that never set its clock), not sent
#: that long ago: it is timed from its receipt.  A day is far beyond any real delay and
#: far below the 1.7e9 s between the two epochs.
CLOCK_EPOCH_GAP = 86400.0
#: Kinds of rejected input; each has its own warning throttle and last reason.
REJECT_KINDS = diagnostics.REJECT_KINDS

# The seed's three-contact unit sphere (used if config/solver_node.yaml is not found);
# positions only, since building a Grasp at import would run a compiled check.
_SEED_POSITIONS = flrs_core.sphere_positions(*zip(*flrs_core.SEED_SPHERE_ANGLES[:3]))
_CONVERGED = flrs_core.Status.CONVERGED

_OPTIMAL_DEFAULTS = inspect.signature(exact.solve_optimal).parameters


def _flrs(name: str, description: str, **kw) -> Param:
    """An FLRS option as ``flrs.<name>``, its default flrs_core's (``FLRS_OPTIONS``)."""
    return Param(f"flrs.{name}", FLRS_OPTIONS[name], description, **kw)


def _optimal(name: str, description: str, **kw) -> Param:
    """An exact-solver option as ``exact.<name>``, its default ``solve_optimal``'s."""
    return Param(f"exact.{name}", _OPTIMAL_DEFAULTS[name].default, description, **kw)


#: The node's parameters.  Solver option defaults are flrs_core's; config/solver_node.yaml
#: overrides the defaults, the command line overrides both (tests/ros/test_solver_node.py
#: checks that the file agrees with this table).
PARAMETERS = (
    Param(
        "method",
        "auto",
        "Solver: "
        + ", ".join(flrs_core.METHODS)
        + " ('auto': FLRS, then an exact solver if FLRS does not converge)",
    ),
    _flrs(
        "convergence_offset",
        "FLRS convergence cone offset dX [N] (seed default 0.05)",
        range=(0.0, 1.0e6),
    ),
    _flrs(
        "stability_offset",
        "FLRS contact-stability cone offset f_c [N] (seed default 0.0)",
        range=(0.0, 1.0e6),
    ),
    _flrs("max_iterations", "FLRS internal-force updates before giving up", range=(0, 100000)),
    _flrs("extrapolate", "FLRS: extrapolate the internal-force update"),
    _flrs(
        "weighting",
        "FLRS pair weighting: fuzzy or analytic",
        constraints="one of: fuzzy, analytic",
    ),
    _flrs(
        "analytic_exponent",
        "FLRS analytic weighting exponent (odd)",
        range=(1, 51),
        constraints="odd",
    ),
    _optimal(
        "cone_shift",
        "Exact solvers: inward cone apex shift c [N] (a safety margin)",
        range=(0.0, 1.0e6),
    ),
    Param(
        "exact.weights",
        [0.0],
        "Exact solvers: per-contact weights of the force norm; [0.0] = solver default",
        constraints="[0.0] (default) or one positive value per contact",
    ),
    Param(
        "exact.warm_start",
        True,
        "optimal: warm-start each solve from the previous solution's dual multiplier",
    ),
    _optimal("max_iterations", "optimal: Newton iteration cap", range=(1, 10000)),
    Param(
        "publish_rate",
        100.0,
        "contact_forces publish rate [Hz]",
        range=(0.1, 10000.0),
        read_only=True,
    ),
    Param(
        "marker_rate",
        10.0,
        "Maximum contact_markers rate [Hz]",
        range=(0.1, 100.0),
        read_only=True,
    ),
    Param("diagnostics_rate", 1.0, "/diagnostics rate [Hz]", range=(0.1, 100.0), read_only=True),
    Param(
        "command_timeout",
        0.5,
        "A command older than this [s] by its header.stamp (a zero stamp: since it was "
        "received) is answered with STATUS_STALE_COMMAND; 0 = never",
        range=(0.0, 3600.0),
    ),
    Param(
        "clock_tolerance",
        0.1,
        "A command stamped more than this [s] ahead of the node's clock (clocks that "
        "disagree) is timed from its receipt instead, and the diagnostics say so",
        range=(0.0, 3600.0),
    ),
    Param(
        "answer_every_command",
        True,
        "Also answer every wrench command as it arrives, so none is superseded unanswered",
    ),
    Param(
        "command_queue_depth",
        100,
        "Depth of the reliable wrench subscription queue (commands waiting to be taken)",
        range=(1, 10000),
        read_only=True,
    ),
    Param("max_contacts", 64, "Geometries with more contacts are rejected", range=(2, 100000)),
    Param(
        "marker_force_scale",
        0.25,
        "Arrow length per newton in contact_markers [m/N]",
        range=(0.0, 1000.0),
    ),
    Param("geometry.frame_id", "object", "Object frame of the default geometry"),
    Param(
        "geometry.positions",
        [float(x) for x in np.round(_SEED_POSITIONS, 12).ravel()],
        "Default geometry: contact points, flat x0 y0 z0 x1 ... [m]",
    ),
    Param(
        "geometry.normals",
        [float(x) + 0.0 for x in np.round(-_SEED_POSITIONS, 12).ravel()],
        "Default geometry: inward normals, flat, same order",
    ),
    Param(
        "geometry.friction",
        [0.4],
        "Default geometry: friction mu > 0, one value or one per contact",
    ),
    Param(
        "geometry.engagement",
        [1.0, 1.0, 1.0],
        "Default geometry: engagement in [0, 1] per contact",
    ),
    Param(
        "geometry.bidirectional",
        [False, False, False],
        "Default geometry: bi-directional flag per contact",
    ),
    Param(
        "autostart",
        True,
        "Configure and activate at start (an unmanaged node, as `ros2 run` starts it); "
        "false = wait in 'unconfigured' for a lifecycle manager",
        read_only=True,
    ),
    Param(
        "report_capacity",
        False,
        "Compute ContactForces.capacity (the largest multiple of the command the grasp "
        "can hold) for every solve; costs about one more solve. false: capacity is "
        "CAPACITY_NOT_COMPUTED (-1)",
    ),
    # The contact model (issue 14; Contact.msg says what each number means): the default
    # geometry's per-contact lists (one value = every contact).
    Param(
        "geometry.names",
        [""],
        "Default geometry: contact names, one per contact ('' = unnamed); [''] = all unnamed",
        constraints="[''] or one name per contact, non-empty names unique",
    ),
    Param(
        "geometry.min_normal_force",
        [0.0],
        "Default geometry: smallest normal force [N] per contact (or one for every "
        "contact), >= 0; 0 on bidirectional contacts",
        constraints="one value or one per contact, each >= 0",
    ),
    Param(
        "geometry.max_normal_force",
        [0.0],
        "Default geometry: largest normal force [N] per contact (or one for every "
        "contact); 0 = no ceiling (+inf is accepted too)",
        constraints="one value or one per contact, each 0 (no ceiling) or >= the minimum",
    ),
    Param(
        "geometry.torsional_friction",
        [0.0],
        "Default geometry: soft-finger coefficient gamma [m] per contact (or one for "
        "every contact), |tau| <= gamma f_n; 0 = point contact",
        constraints="one value or one per contact, each >= 0; 0 on bidirectional contacts",
    ),
)
#: Built-in defaults by name (the table's).
DEFAULTS = defaults(PARAMETERS)

_GEOMETRY_KEYS = (
    "geometry.positions",
    "geometry.normals",
    "geometry.friction",
    "geometry.engagement",
    "geometry.bidirectional",
    "geometry.frame_id",
    "geometry.names",
    "geometry.min_normal_force",
    "geometry.max_normal_force",
    "geometry.torsional_friction",
)


def _qos_overrides() -> QoSOverridingOptions:
    """QoS parameter overrides (``qos_overrides./<topic>.<publisher|subscription>.<policy>``,
    read only, set at start with ``-p`` or a params file): e.g. a best-effort teleop is
    matched with ``qos_overrides./wrench.subscription.reliability: best_effort``."""
    return QoSOverridingOptions(
        [
            QoSPolicyKind.HISTORY,
            QoSPolicyKind.DEPTH,
            QoSPolicyKind.RELIABILITY,
            QoSPolicyKind.DURABILITY,
        ]
    )


class _Refused(Exception):
    """A solve request answered with ``status`` and ``reason`` instead of a solve."""

    def __init__(self, status: int, reason: str):
        super().__init__(reason)
        self.status, self.reason = status, reason


@dataclass(slots=True, eq=False)
class _Command:
    """The latest wrench command.  ``origin_ns`` is the instant its age counts from (its
    header.stamp, or its receipt for a zero or future stamp); ``rejected`` is the reason
    it was refused, or "" (a rejected command is still the latest: it ends the validity
    of the one before)."""

    wrench: np.ndarray | None
    stamp: object
    frame_id: str
    received_ns: int
    origin_ns: int
    rejected: str = ""


class SolverNode(NodeBase, LifecycleNode):
    """Contact-force solver node (see the module docstring)."""

    def __init__(self, node_name: str = "solver_node", **kwargs):
        super().__init__(node_name, **kwargs)
        self._init_counters()
        self._active = False
        self._configured = False
        self._transition_error = ""
        self._entities = []
        self._timers = []
        self._reset_state()
        # Parameters are declared (and can be set) in every lifecycle state; they are
        # checked and put to use by on_configure.
        self._values = declare_parameters(self, PARAMETERS, "solver_node")
        self._answer_every = bool(self._values["answer_every_command"])
        self._ros_clock = self.get_clock()  # the same object every call; now() per callback
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        if self._values["autostart"]:
            self._autostart()
        else:
            self.get_logger().info(
                "unconfigured; waiting for a lifecycle manager "
                "(change_state: configure, then activate)"
            )

    def _init_counters(self) -> None:
        """The counters the diagnostics report; they run across lifecycle transitions."""
        self.callback_errors = 0
        self._solver_errors = 0
        #: Wrench commands taken, in any state (valid or rejected): shows from outside
        #: that a command arrived at an inactive node, which answers nothing.
        self._commands_received = 0
        self._rejected = dict.fromkeys(REJECT_KINDS, 0)
        #: The last reason per kind of rejected input, and when it was last logged
        #: (per kind: a bad geometry right after a bad wrench is still warned about).
        self._last_reason = dict.fromkeys(REJECT_KINDS, "")
        self._warned_at = dict.fromkeys(REJECT_KINDS, -math.inf)
        self._unwarned = dict.fromkeys(REJECT_KINDS, 0)
        self._clock_notes = {"zero_stamp": 0, "future_stamp": 0, "past_stamp": 0}
        self._last_clock_note = ""
        self._solves = 0
        self._fallbacks = 0
        self._window = diagnostics.Window()

    def _autostart(self) -> None:
        """What `ros2 run flrs_ros solver_node` always did: configure and activate now
        (a failed configure raises ValueError, a failed activate RuntimeError)."""
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise ValueError(self._transition_error or "configure failed")
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise RuntimeError(self._transition_error or "activate failed")

    def _reset_state(self) -> None:
        """The solver's state as before on_configure (also after cleanup)."""
        self._stream_msg = ContactForces()  # reused by the stream (see conv.fill_forces)
        self._options = {}
        #: One flrs_core.Solver per method for the current geometry (made on first use;
        #: each holds its own warm start).
        self._solvers = {}
        self._grasp = None
        self._frame_id = ""
        self._geometry_ns = None
        #: True once a ContactGeometry message has replaced the default geometry; from
        #: then on the geometry.* parameters only change the default, never the grasp
        #: in use (the topic is latched: a controller would not resend it).
        self._geometry_from_topic = False
        self._pending_grasp = None
        self._command = None
        self._dirty = True
        self._output = None
        self._last_result = None
        self._marker_dirty = True
        self._marker_count = 0
        self._unmatched_seen = {}
        self._ticks = 0
        self._ticks_made_up = 0
        self._tick0_ns = 0
        self._warmup_s = 0.0

    # ----------------------------------------------------------------------------------
    # Lifecycle (rclpy.lifecycle): unconfigured -> inactive -> active and back
    # ----------------------------------------------------------------------------------

    def _failed(self, transition: str, reason: str) -> TransitionCallbackReturn:
        self._transition_error = f"{transition} failed: {reason}"
        if stopping(self.context):
            # a stop signal landed meanwhile: its rcl errors are the stop, not a failure
            self.get_logger().info(f"{transition} interrupted ({reason}): the process is stopping")
        else:
            self.get_logger().error(self._transition_error)
        return TransitionCallbackReturn.FAILURE

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Check the parameters, build the solver and the default geometry, load or
        compile the kernels (flrs_core.warmup) and create the topics, the service and the
        timers.  Publishers stay disabled until on_activate."""
        t0 = time.perf_counter()
        try:
            values = {name: plain(self.get_parameter(name).value) for name in DEFAULTS}
            self._reset_state()
            reason = self._check_values(values)
            if reason:
                return self._failed("configure", f"invalid parameters: {reason}")
            self._values = values
            self._answer_every = bool(values["answer_every_command"])
            self._options = self._solver_options(values)
            grasp, frame = self._grasp_from_values(values)
            self._set_geometry(grasp, frame)
            self._warm_up()
            self._create_entities(values)
        except Exception as exc:  # noqa: BLE001 -- reported, the node stays unconfigured
            self._release()
            return self._failed("configure", repr(exc))
        self._configured = True
        self.get_logger().info(
            f"configured in {time.perf_counter() - t0:.2f} s: method={values['method']}, "
            f"{self._grasp.m} contacts in frame '{self._frame_id}', publish_rate="
            f"{values['publish_rate']} Hz, answer_every_command="
            f"{values['answer_every_command']} (warm-up {self._warmup_s:.2f} s)"
        )
        return super().on_configure(state)

    def _create_entities(self, values: dict) -> None:
        # No QoS event handlers on these (see node_base.quiet_pub): the diagnostics report peers
        # whose QoS or type does not match instead.  contact_forces and contact_markers
        # are lifecycle publishers: they publish only while the node is active.
        self._forces_pub = self.create_lifecycle_publisher(
            ContactForces,
            "contact_forces",
            FORCES_QOS,
            event_callbacks=quiet_pub(),
            qos_overriding_options=_qos_overrides(),
        )
        self._marker_pub = self.create_lifecycle_publisher(
            MarkerArray, "contact_markers", MARKER_QOS, event_callbacks=quiet_pub()
        )
        # Diagnostics also report an inactive node.
        self._diag_pub = self.create_publisher(
            DiagnosticArray, "/diagnostics", 10, event_callbacks=quiet_pub()
        )
        wrench_qos = qos.with_depth(WRENCH_QOS, values["command_queue_depth"])
        self._wrench_sub = self._subscription(WrenchStamped, "wrench", self._on_wrench, wrench_qos)
        self._geometry_sub = self._subscription(
            ContactGeometry, "contact_geometry", self._on_geometry, GEOMETRY_QOS
        )
        self._solve_srv = self.create_service(
            SolveGrasp, "solve", self._on_solve, qos_profile=SERVICE_QOS
        )
        self._entities = [
            ("lifecycle_publisher", self._forces_pub),
            ("lifecycle_publisher", self._marker_pub),
            ("publisher", self._diag_pub),
            ("subscription", self._wrench_sub),
            ("subscription", self._geometry_sub),
            ("service", self._solve_srv),
        ]
        self._period_ns = int(round(1e9 / values["publish_rate"]))
        self._publish_timer = self.create_timer(1.0 / values["publish_rate"], self._on_publish)
        self._marker_timer = self.create_timer(1.0 / values["marker_rate"], self._on_markers)
        self._publish_timer.cancel()  # started by on_activate
        self._marker_timer.cancel()
        self._diag_timer = self.create_timer(1.0 / values["diagnostics_rate"], self._on_diagnostics)
        self._timers = [self._publish_timer, self._marker_timer, self._diag_timer]

    def _subscription(self, msg_type, topic: str, callback, qos_profile):
        """A subscription without QoS event handlers, its QoS overridable at start."""
        return self.create_subscription(
            msg_type,
            topic,
            callback,
            qos_profile,
            event_callbacks=quiet_sub(),
            qos_overriding_options=_qos_overrides(),
        )

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Enable the publishers and start the stream: the latest command (one taken
        while inactive included) is answered at the next tick."""
        ret = super().on_activate(state)
        if ret != TransitionCallbackReturn.SUCCESS:
            return ret
        self._ticks = 0
        self._tick0_ns = self._ros_clock.now().nanoseconds
        self._dirty = True
        self._marker_dirty = True
        self._active = True
        self._publish_timer.reset()
        self._marker_timer.reset()
        # "ready:" is what scripts and tests wait for (as before the lifecycle).
        self.get_logger().info(
            f"ready: active, answering commands (method={self._values['method']}, "
            f"{self._grasp.m} contacts in frame '{self._frame_id}')"
        )
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop publishing forces and markers; keep the geometry, the latest command, the
        warm start and the counters.  Commands and geometries still arrive and are
        checked; the service refuses."""
        self._active = False
        self._publish_timer.cancel()
        self._marker_timer.cancel()
        self._clear_markers()  # while the lifecycle publisher is still enabled
        self.get_logger().info("inactive: not publishing contact forces")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the topics, the service, the timers and the solver state."""
        self._release()
        self.get_logger().info("cleaned up: unconfigured")
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self._active:  # from active: the viewer must not keep the last forces
            self._clear_markers()
        self._release()
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS  # back to unconfigured

    def _clear_markers(self) -> None:
        """Replace the latched markers with a DELETEALL (see markers.clear_markers); the
        next activation draws them again."""
        try:
            self._marker_pub.publish(
                markers.clear_markers(frame_id=self._frame_id, stamp=self._ros_clock.now().to_msg())
            )
        except Exception as exc:  # noqa: BLE001 -- a transition must not fail on it
            self.get_logger().warning(f"could not clear contact_markers: {exc!r}")
        self._marker_count = 0
        self._marker_dirty = True

    def _release(self) -> None:
        self._active = False
        self._configured = False
        for timer in self._timers:
            self.destroy_timer(timer)
        self._timers = []
        for kind, entity in self._entities:
            if kind == "lifecycle_publisher":
                self.destroy_lifecycle_publisher(entity)
            elif kind == "publisher":
                self.destroy_publisher(entity)
            elif kind == "subscription":
                self.destroy_subscription(entity)
            else:
                self.destroy_service(entity)
        self._entities = []
        self._reset_state()

    @property
    def lifecycle_state(self) -> str:
        """The current lifecycle state's label ("unconfigured", "inactive", "active")."""
        return self._state_machine.current_state[1]

    # ----------------------------------------------------------------------------------
    # Parameters
    # ----------------------------------------------------------------------------------

    def _check_values(self, values: dict) -> str:
        """Reason why a full set of parameter values is invalid, or ``""``."""
        methods = flrs_core.METHODS
        if values["method"] not in methods:
            return f"method '{values['method']}' is not one of {', '.join(methods)}"
        if values["flrs.analytic_exponent"] % 2 != 1:
            return f"flrs.analytic_exponent must be odd, got {values['flrs.analytic_exponent']}"
        if values["flrs.weighting"] not in WEIGHTINGS:
            return f"flrs.weighting '{values['flrs.weighting']}' is not one of fuzzy, analytic"
        weights = list(values["exact.weights"])
        if weights and not (len(weights) == 1 and weights[0] == 0.0):
            if not all(math.isfinite(w) and w > 0.0 for w in weights):
                return "exact.weights must be [0.0] (default) or positive finite values"
            m = getattr(getattr(self, "_grasp", None), "m", None)
            if m is not None and len(weights) != m:
                return f"exact.weights needs one value per contact ({m}), got {len(weights)}"
        current = getattr(self, "_grasp", None)
        if current is not None and current.m > values["max_contacts"]:
            return (
                f"max_contacts {values['max_contacts']} is below the {current.m} contacts "
                "of the geometry in use"
            )
        try:
            self._grasp_from_values(values)
        except conv.ConversionError as exc:
            return f"default geometry: {exc}"
        return ""

    def _grasp_from_values(self, values: dict):
        msg = conv.geometry_from_lists(
            values["geometry.positions"],
            values["geometry.normals"],
            values["geometry.friction"],
            engagement=values["geometry.engagement"],
            bidirectional=values["geometry.bidirectional"],
            frame_id=values["geometry.frame_id"],
            names=values["geometry.names"],
            min_normal_force=values["geometry.min_normal_force"],
            max_normal_force=values["geometry.max_normal_force"],
            torsional_friction=values["geometry.torsional_friction"],
            stamp_ns=self.get_clock().now().nanoseconds,  # ContactForces.geometry_stamp
        )
        return conv.geometry_to_grasp(msg, max_contacts=values["max_contacts"]), values[
            "geometry.frame_id"
        ]

    @staticmethod
    def _solver_options(values: dict) -> dict:
        """The solver options of the parameters, per method family: ``flrs``, ``exact``
        (both exact solvers), ``optimal`` (its own), ``warm_start``."""
        flrs = {
            name.removeprefix("flrs."): value
            for name, value in values.items()
            if name.startswith("flrs.")
        }
        weights = list(values["exact.weights"])
        exact = {"cone_shift": values["exact.cone_shift"]}
        optimal = {"max_iterations": values["exact.max_iterations"]}
        if weights and not (len(weights) == 1 and weights[0] == 0.0):
            exact["weights"] = np.asarray(weights, dtype=np.float64)
        return {
            "flrs": flrs,
            "exact": exact,
            "optimal": optimal,
            "warm_start": values["exact.warm_start"],
        }

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        try:
            values = dict(self._values)
            for p in parameters:
                if p.name not in values:
                    continue
                values[p.name] = plain(p.value)
            reason = self._check_values(values)
            if reason:
                self._reject("parameter", reason)
                return SetParametersResult(successful=False, reason=reason)
            if (
                any(p.name in _GEOMETRY_KEYS for p in parameters)
                and self._configured
                and not self._geometry_from_topic
            ):
                self._pending_grasp = self._grasp_from_values(values)
            return SetParametersResult(successful=True)
        except Exception as exc:  # noqa: BLE001
            self.callback_errors += 1
            return SetParametersResult(successful=False, reason=f"could not check: {exc!r}")

    def _after_set_parameters(self, parameters) -> None:
        try:
            for p in parameters:
                if p.name in self._values:
                    self._values[p.name] = plain(p.value)
            self._options = self._solver_options(self._values)
            self._answer_every = bool(self._values["answer_every_command"])
            self._solvers = {}  # new options: new Solvers (cold)
            if self._pending_grasp is not None:
                grasp, frame = self._pending_grasp
                self._pending_grasp = None
                self._set_geometry(grasp, frame)
            elif self._geometry_from_topic and any(p.name in _GEOMETRY_KEYS for p in parameters):
                self.get_logger().info(
                    "default geometry parameters changed; the geometry received on "
                    "contact_geometry stays in use"
                )
            self._dirty = True
        except Exception as exc:  # noqa: BLE001
            self.callback_errors += 1
            self.get_logger().error(f"applying parameters failed: {exc!r}")

    # ----------------------------------------------------------------------------------
    # Solving
    # ----------------------------------------------------------------------------------

    def _warm_up(self) -> None:
        t0 = time.perf_counter()
        # A node built in a process that has not prepared the kernels (main() does, before
        # rclpy) says whether it compiles or loads them.
        fresh = flrs_core.kernel_counts()[0] == 0
        flrs_core.warmup(progress=self.get_logger().info if fresh else None)
        q = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        # flrs_core.warmup() covers FLRS; "optimal" (auto's fallback) has its own kernel.
        for method in dict.fromkeys(("flrs", "optimal", self._values["method"])):
            if method == "flrs" and (self._grasp.has_force_bounds or self._grasp.has_soft_contacts):
                continue  # FLRS refuses the contact model (issue 14); auto skips it there
            try:
                self._solver(method, self._grasp).solve(q)
            except Exception as exc:  # noqa: BLE001 -- reported, the node still starts
                self.get_logger().warning(f"warm-up solve with method={method} failed: {exc!r}")
        self._warmup_s = time.perf_counter() - t0

    def _solver(self, method: str, grasp) -> flrs_core.Solver:
        """The Solver of ``method``: the one kept for the current grasp (made on first
        use), a new one for another grasp (a service request's geometry)."""
        if grasp is not self._grasp:
            return flrs_core.Solver(grasp, method, **self._method_options(method, grasp.m))
        solver = self._solvers.get(method)
        if solver is None:
            solver = flrs_core.Solver(grasp, method, **self._method_options(method, grasp.m))
            self._solvers[method] = solver
        return solver

    def _method_options(self, method: str, m: int) -> dict:
        """Options of a Solver of ``method`` for ``m`` contacts (``auto``: the FLRS
        options, the exact solver's as ``fallback_options``).  ``exact.weights`` for
        another number of contacts are left out (solver defaults), with a warning."""
        options = self._options
        if method == "flrs":
            return dict(options["flrs"])
        exact = dict(options["exact"])
        w = exact.get("weights")
        if w is not None and w.shape[0] != m:
            exact.pop("weights")
            self.get_logger().warning(
                f"exact.weights has {w.shape[0]} values but the grasp {m} contacts; "
                "using default weights",
                throttle_duration_sec=THROTTLE_S,
            )
        if method == "clarabel":
            return exact
        exact.update(options["optimal"])
        if not options["warm_start"]:
            exact["warm_start"] = False  # every solve cold
        if method == "auto":
            return dict(options["flrs"], fallback_options=exact)
        return exact

    def _solve(
        self,
        grasp,
        frame_id: str,
        wrench: np.ndarray,
        method: str,
        command_stamp,
        now_ns: int,
        out: ContactForces | None = None,
        capacity: bool = False,
    ):
        """Solve and write the ContactForces message (into ``out`` if given, which the
        stream reuses); never raises.  Returns ``(message, result or None)``.  With
        ``capacity`` or the ``report_capacity`` parameter, also the grasp's capacity
        along ``wrench`` (conv.wrench_capacity)."""
        t0 = time.perf_counter()
        try:
            result = self._solver(method, grasp).solve(wrench)
        except flrs_core.FLRSInputError as exc:
            self._window.rejected += 1
            status, text = ContactForces.STATUS_INVALID_INPUT, str(exc)
        except Exception as exc:  # noqa: BLE001 -- a solver bug must not stop the node
            self._count_solver_error()
            self.get_logger().error(f"solver raised {exc!r}", throttle_duration_sec=THROTTLE_S)
            status = ContactForces.STATUS_SOLVER_ERROR
            text = f"solver raised {type(exc).__name__}: {exc}"
        else:
            dt = time.perf_counter() - t0
            self._count(result, dt)
            if out is None:
                out = ContactForces()
            cap = None
            if capacity or self._values["report_capacity"]:
                cap = self._capacity(grasp, wrench, result)
            msg = conv.fill_forces(
                out,
                result,
                frame_id=frame_id,
                stamp_ns=now_ns,
                command_stamp=command_stamp,
                solve_time=dt,
                grasp=grasp,
                capacity=cap,
            )
            if msg is out:
                return msg, result
            # Non-finite forces: withheld, reported as a solver error.
            if result.status is not flrs_core.Status.FAILED:
                self._count_solver_error()
            self.get_logger().error(msg.message, throttle_duration_sec=THROTTLE_S)
            return msg, None
        stamp = conv.ns_to_time(now_ns)
        msg = conv.status_forces(
            status, text, stamp=stamp, frame_id=frame_id, command_stamp=command_stamp, method=method
        )
        return msg, None

    def _count(self, result, seconds: float) -> None:
        """Account for a solve that returned ``result``: the window, the totals (a
        FAILED result is a solver error)."""
        fallbacks = int(result.fallbacks)
        self._window.record(result.status is _CONVERGED, int(result.iterations), seconds, fallbacks)
        self._solves += 1
        self._fallbacks += fallbacks
        if result.status is flrs_core.Status.FAILED:
            self._count_solver_error()

    def _count_solver_error(self) -> None:
        self._solver_errors += 1
        self._window.errors += 1

    def _capacity(self, grasp, wrench, result):
        """The capacity of ``grasp`` along ``wrench`` (None if it could not be computed:
        logged, throttled; the forces are still published)."""
        exact = result.method in ("optimal", "clarabel")  # the cones of who answered
        try:
            return conv.wrench_capacity(
                grasp, wrench, result, cone_shift=self._values["exact.cone_shift"] if exact else 0.0
            )
        except Exception as exc:  # noqa: BLE001 -- the forces do not depend on it
            self.get_logger().warning(
                f"capacity not computed: {exc!r}", throttle_duration_sec=THROTTLE_S
            )
            return None

    def _current_output(self, now_ns: int | None = None) -> ContactForces:
        """The message for this instant: cached, freshly solved, or a status."""
        if now_ns is None:
            now_ns = self._ros_clock.now().nanoseconds
        cmd = self._command
        if self._grasp is None or cmd is None:
            return self._not_yet(now_ns)
        stale = self._stale(cmd, now_ns)
        if stale is not None:
            return stale
        if self._dirty or self._output is None:
            self._dirty = False
            self._output, self._last_result = self._answer(cmd, now_ns)
            self._marker_dirty = True
        return self._output

    def _not_yet(self, now_ns: int) -> ContactForces:
        """NO_GEOMETRY, or NO_COMMAND: nothing to solve yet."""
        if self._grasp is None:
            return conv.status_forces(
                ContactForces.STATUS_NO_GEOMETRY,
                "no contact geometry yet",
                stamp=conv.ns_to_time(now_ns),
            )
        return conv.status_forces(
            ContactForces.STATUS_NO_COMMAND,
            "no wrench command yet",
            stamp=conv.ns_to_time(now_ns),
            frame_id=self._frame_id,
        )

    def _stale(self, cmd: _Command, now_ns: int) -> ContactForces | None:
        """STALE_COMMAND when ``cmd`` is older than ``command_timeout`` (> 0), else None.
        The forces of a stale command are dropped (the markers too) and the next command
        is solved afresh."""
        timeout = self._values["command_timeout"]
        if timeout <= 0.0:
            return None
        age = (now_ns - cmd.origin_ns) * 1e-9
        if age <= timeout:
            return None
        if self._last_result is not None:
            self._last_result = None
            self._marker_dirty = True
            self._dirty = True
        since = "received" if cmd.origin_ns == cmd.received_ns else "stamped"
        return conv.status_forces(
            ContactForces.STATUS_STALE_COMMAND,
            f"latest command is {age:.3f} s old, {since} (command_timeout {timeout} s)",
            stamp=conv.ns_to_time(now_ns),
            frame_id=self._frame_id,
            command_stamp=cmd.stamp,
        )

    def _answer(self, cmd: _Command, now_ns: int):
        """``(message, result or None)`` for the latest command: INVALID_INPUT for a
        rejected one or one in another frame, else the solve (into the stream's
        message)."""
        if cmd.rejected or (cmd.frame_id and cmd.frame_id != self._frame_id):
            reason = cmd.rejected or (
                f"command frame '{cmd.frame_id}' differs from geometry frame '{self._frame_id}'"
            )
            msg = conv.status_forces(
                ContactForces.STATUS_INVALID_INPUT,
                f"command rejected: {reason}",
                stamp=conv.ns_to_time(now_ns),
                frame_id=self._frame_id,
                command_stamp=cmd.stamp,
            )
            return msg, None
        return self._solve(
            self._grasp,
            self._frame_id,
            cmd.wrench,
            self._values["method"],
            cmd.stamp,
            now_ns,
            self._stream_msg,
        )

    def _set_geometry(self, grasp, frame_id: str) -> None:
        old = self._grasp
        if old is not None and frame_id == self._frame_id and grasp.m == old.m:
            self._update_solvers(grasp)  # each keeps its warm start if the contacts moved little
        else:
            self._solvers = {}
        self._grasp = grasp
        self._frame_id = frame_id
        self._geometry_ns = self.get_clock().now().nanoseconds
        self._dirty = True
        self._marker_dirty = True
        self._last_result = None

    def _update_solvers(self, grasp) -> None:
        """``Solver.update(grasp)`` for each Solver kept (one that refuses the new grasp
        is dropped: the next solve makes a new one and says why)."""
        for method, solver in list(self._solvers.items()):
            try:
                solver.update(grasp)
            except flrs_core.FLRSInputError:
                del self._solvers[method]

    def _reject(self, kind: str, reason: str) -> None:
        """Count a rejected input, keep its reason, warn (throttled per kind)."""
        self._rejected[kind] += 1
        self._window.rejected += 1
        self._last_reason[kind] = reason
        t = time.monotonic()
        if t - self._warned_at[kind] >= THROTTLE_S:
            more = self._unwarned[kind]
            self._warned_at[kind] = t
            self._unwarned[kind] = 0
            self.get_logger().warning(
                f"rejected {kind}: {reason}"
                + (f" ({more} more rejected since the last warning)" if more else "")
            )
        else:
            self._unwarned[kind] += 1

    def _command_origin(self, stamp, received_ns: int) -> int:
        """When a command's age starts: its header.stamp; its receipt when the stamp is
        zero, or when the stamp shows that the sender's clock is not this node's:
        ahead of it by more than ``clock_tolerance``, or behind it by more than
        ``CLOCK_EPOCH_GAP`` (sim time against system time, an unset clock)."""
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        if stamp_ns == 0:
            self._clock_notes["zero_stamp"] += 1
            return received_ns
        ahead = stamp_ns - received_ns
        if ahead > self._values["clock_tolerance"] * 1e9:
            self._clock_notes["future_stamp"] += 1
            self._clock_note(
                f"a command stamped {ahead * 1e-9:.3f} s ahead of this node's "
                "clock (clocks disagree?) is timed from its receipt"
            )
            return received_ns
        if -ahead > CLOCK_EPOCH_GAP * 1e9:
            self._clock_notes["past_stamp"] += 1
            self._clock_note(
                f"a command stamped {-ahead * 1e-9:.6g} s behind this node's "
                "clock (another clock: sim time? use_sim_time must agree) is "
                "timed from its receipt"
            )
            return received_ns
        return stamp_ns

    def _clock_note(self, note: str) -> None:
        self._last_clock_note = note
        self.get_logger().warning(note, throttle_duration_sec=10.0)

    # ----------------------------------------------------------------------------------
    # Callbacks
    # ----------------------------------------------------------------------------------

    @guarded("wrench")
    def _on_wrench(self, msg: WrenchStamped) -> None:
        now_ns = self._ros_clock.now().nanoseconds
        self._commands_received += 1
        stamp = msg.header.stamp
        frame = msg.header.frame_id
        reason = ""
        q = None
        try:
            q = conv.wrench_to_array(msg)
        except conv.ConversionError as exc:
            reason = str(exc)
        if not reason and frame and frame != self._frame_id:
            reason = (
                f"wrench frame '{frame}' differs from the geometry frame "
                f"'{self._frame_id}'; transform the wrench first"
            )
        self._command = _Command(
            q, stamp, frame, now_ns, self._command_origin(stamp, now_ns), reason
        )
        self._dirty = True
        if reason:
            self._reject("wrench", reason)
        if self._answer_every and self._active:
            self._forces_pub.publish(self._current_output(now_ns))

    @guarded("contact_geometry")
    def _on_geometry(self, msg: ContactGeometry) -> None:
        try:
            grasp = conv.geometry_to_grasp(
                msg,
                max_contacts=self._values["max_contacts"],
                received_ns=self._ros_clock.now().nanoseconds,
            )
            if not msg.header.frame_id:
                raise conv.ConversionError(
                    "geometry.header.frame_id",
                    "is empty; name the object frame the contacts are given in",
                )
        except conv.ConversionError as exc:
            # Answered once, with the geometry's stamp (as command_stamp) and the reason;
            # the last valid geometry stays in force.
            reason = f"contact_geometry rejected, the previous geometry stays in force: {exc}"
            self._reject("geometry", str(exc))
            if self._active:
                self._forces_pub.publish(
                    conv.status_forces(
                        ContactForces.STATUS_INVALID_INPUT,
                        reason,
                        stamp=conv.ns_to_time(self._ros_clock.now().nanoseconds),
                        frame_id=msg.header.frame_id,
                        command_stamp=msg.header.stamp,
                    )
                )
            return
        self._geometry_from_topic = True
        self._set_geometry(grasp, msg.header.frame_id)

    @guarded("publish timer")
    def _on_publish(self) -> None:
        """One message per tick, and the ticks a late executor missed.

        rcl skips timer periods that passed while the executor was busy, so at 1 kHz on a
        loaded machine a plain timer publishes well below ``publish_rate``.  Each tick
        therefore publishes as many messages as periods have passed since the previous
        one (the current output, which is the same for all of them), at most
        ``MAX_CATCH_UP`` extra; a longer gap is not made up.
        """
        if not self._active:
            return
        now_ns = self._ros_clock.now().nanoseconds
        due = (now_ns - self._tick0_ns) // self._period_ns
        behind = due - self._ticks
        if behind > MAX_CATCH_UP + 1:
            self._ticks = due - (MAX_CATCH_UP + 1)  # too far behind: drop the rest
            behind = MAX_CATCH_UP + 1
        msg = self._current_output(now_ns)
        publish = self._forces_pub.publish
        publish(msg)
        for _ in range(behind - 1):
            publish(msg)
        if behind > 1:
            self._ticks_made_up += behind - 1
        self._ticks += max(behind, 1)

    @guarded("marker timer")
    def _on_markers(self) -> None:
        if not self._active or not self._marker_dirty or self._grasp is None:
            return
        self._marker_dirty = False
        result = self._last_result
        forces = None if result is None else result.forces
        converged = bool(result is not None and result.converged)
        array = markers.result_to_markers(
            self._grasp,
            forces,
            converged,
            frame_id=self._frame_id,
            stamp=self.get_clock().now().to_msg(),
            force_scale=self._values["marker_force_scale"],
            previous_count=self._marker_count,
            torques=None if result is None else result.torques,
        )
        self._marker_count = self._grasp.m
        self._marker_pub.publish(array)

    def _on_solve(self, request: SolveGrasp.Request, response: SolveGrasp.Response):
        try:
            return self._serve(request, response)
        except Exception as exc:  # noqa: BLE001
            self.callback_errors += 1
            self.get_logger().error(
                f"solve service failed: {exc!r}", throttle_duration_sec=THROTTLE_S
            )
            response.success = False
            response.message = f"internal error: {exc!r}"
            response.result.status = ContactForces.STATUS_SOLVER_ERROR
            response.result.message = response.message
            return response

    def _serve(self, request, response):
        now_ns = self._ros_clock.now().nanoseconds
        invalid = ContactForces.STATUS_INVALID_INPUT
        try:
            method = self._request_method(request)
            grasp, frame = self._request_grasp(request, now_ns)
            q = conv.wrench_to_array(request.wrench)
        except _Refused as exc:
            return self._refuse(request, response, exc.status, exc.reason, now_ns)
        except conv.ConversionError as exc:
            return self._refuse(request, response, invalid, str(exc), now_ns)
        msg, _ = self._solve(
            grasp, frame, q, method, None, now_ns, response.result, request.report_capacity
        )
        response.result = msg
        response.success = msg.status == ContactForces.STATUS_CONVERGED
        response.message = msg.message
        return response

    def _request_method(self, request) -> str:
        """The method a request is solved with; _Refused when the node is not active
        (refused, not "unset": a client that checks only the status must see that nothing
        was solved and why) or the method is unknown."""
        if not self._active:
            raise _Refused(
                ContactForces.STATUS_INVALID_INPUT,
                f"request refused: solver_node is {self.lifecycle_state}, not "
                "active; activate it (lifecycle change_state) first",
            )
        method = request.method or self._values["method"]
        if method not in flrs_core.METHODS:
            raise _Refused(
                ContactForces.STATUS_INVALID_INPUT,
                f"method '{method}' is not one of {', '.join(flrs_core.METHODS)}",
            )
        return method

    def _request_grasp(self, request, now_ns: int) -> tuple:
        """``(grasp, frame_id)`` of a request: its geometry, or the current one when it
        has no contacts.  ConversionError for a bad geometry, _Refused for one without a
        frame or for no geometry at all."""
        if not request.geometry.contacts:
            if self._grasp is None:
                raise _Refused(
                    ContactForces.STATUS_NO_GEOMETRY, "no geometry given and none current"
                )
            return self._grasp, self._frame_id
        grasp = conv.geometry_to_grasp(
            request.geometry, max_contacts=self._values["max_contacts"], received_ns=now_ns
        )
        if not request.geometry.header.frame_id:  # as the topic: a geometry names its frame
            raise _Refused(
                ContactForces.STATUS_INVALID_INPUT,
                "geometry.header.frame_id is empty; name the object frame the "
                "contacts are given in",
            )
        return grasp, request.geometry.header.frame_id

    def _refuse(self, request, response, status: int, reason: str, now_ns: int):
        """Answer a request with ``status`` and ``reason`` (counted as a rejected request)."""
        self._reject("request", reason)
        response.result = conv.status_forces(
            status,
            reason,
            stamp=conv.ns_to_time(now_ns),
            frame_id=request.geometry.header.frame_id,
        )
        response.success = False
        response.message = reason
        return response

    @guarded("diagnostics timer")
    def _on_diagnostics(self) -> None:
        now = self.get_clock().now()
        state = self._diagnostics_state(now.nanoseconds)
        self._window = diagnostics.Window()
        level, text, values = diagnostics.report(state)
        name = self.get_fully_qualified_name()
        status = DiagnosticStatus(
            level=level,
            name=f"{name}: contact force solver",
            message=text,
            hardware_id=name,
            values=[KeyValue(key=k, value=v) for k, v in values],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = now.to_msg()
        self._diag_pub.publish(array)

    def _diagnostics_state(self, now_ns: int) -> diagnostics.SolverState:
        """What the diagnostics report is made of (the current window included)."""
        last = self._output
        return diagnostics.SolverState(
            now_ns=now_ns,
            window=self._window,
            method=self._values["method"],
            lifecycle_state=self.lifecycle_state,
            active=self._active,
            contacts=None if self._grasp is None else self._grasp.m,
            frame_id=self._frame_id,
            geometry_ns=self._geometry_ns,
            command=self._command,
            command_timeout=self._values["command_timeout"],
            last_status=None if last is None else conv.status_name(last.status),
            last_converged=last is not None and last.converged,
            unmatched=self._unmatched(),
            solves_total=self._solves,
            fallbacks_total=self._fallbacks,
            commands_received=self._commands_received,
            solver_errors=self._solver_errors,
            ticks_made_up=self._ticks_made_up,
            callback_errors=self.callback_errors,
            rejected=self._rejected,
            last_reason=self._last_reason,
            clock_notes=self._clock_notes,
            clock_note=self._last_clock_note,
        )

    def _unmatched(self) -> dict:
        """Peers on the graph that DDS did not match with this node (QoS or type mismatch).

        Replaces rclpy's per-entity QoS event handlers (see
        :func:`~flrs_ros.node_base.quiet_pub`): compares the graph's publisher/subscriber
        counts with the matched counts, and reports a difference only when two reports in
        a row see it (discovery is not atomic), with a throttled warning.
        """
        counts = {
            "wrench publishers": self.count_publishers("wrench")
            - self._wrench_sub.get_publisher_count(),
            "contact_forces subscribers": self.count_subscribers("contact_forces")
            - self._forces_pub.get_subscription_count(),
        }
        out = {}
        for what, n in counts.items():
            if n > 0 and self._unmatched_seen.get(what, 0) > 0:
                out[what] = n
                self.get_logger().warning(
                    f"{n} {what} on the graph are not matched with this node: incompatible "
                    "QoS (e.g. best effort vs reliable) or message type",
                    throttle_duration_sec=10.0,
                )
            self._unmatched_seen[what] = n
        return out

    # ----------------------------------------------------------------------------------
    # Introspection (tests, benchmarks)
    # ----------------------------------------------------------------------------------

    @property
    def grasp(self):
        """The current flrs_core.Grasp (None if none)."""
        return self._grasp

    @property
    def rejected(self) -> dict:
        """Rejected-input counts by kind (a copy)."""
        return dict(self._rejected)


def main(args=None) -> int:
    """Console entry point ``solver_node [--ros-args ...]``: the kernels, then
    :func:`flrs_ros.node_base.run` (exit 0 when stopped, 1 with the reason for bad
    parameters).

    A SingleThreadedExecutor: rclpy's experimental EventsExecutor answers an in-process
    service call about 2.5x faster, but with the Kilted wheels its ``spin()`` holds the
    GIL while it polls (about 90 % of a core when idle), so neither rclpy's signal
    handling nor a Python handler that would call ``executor.shutdown()`` from another
    thread ever runs: SIGINT and SIGTERM do not stop it.
    """
    # The kernels before rclpy: a first start compiles for four to five minutes, and says so;
    # a signal meanwhile stops the process at once (exit 0) instead of after the compile.
    if not prepare_kernels("solver_node"):
        exit_now(0)
    return run("solver_node", SolverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())

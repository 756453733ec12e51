"""What the three nodes share: parameter tables, quiet publishers, guarded callbacks and
one console ``run``.

* :class:`Param` -- one row of a node's parameter table (name, default, description,
  range, read-only flag, constraints); the parameter's type is its default's.
  :func:`declare_parameters` declares a whole table, with the packaged
  ``config/<node>.yaml`` values as the defaults (:mod:`flrs_ros.params`).
* :class:`NodeBase` -- a mixin for ``Node`` and ``LifecycleNode``: publishers without
  QoS event handlers unless given (:func:`quiet_pub`), and the hook that
  :func:`guarded` callbacks report a failure to.
* :func:`run` -- the console entry point's life: rclpy up, the node, spin until stopped,
  everything down, and the exit code; a SIGINT or SIGTERM at any point of that is a stop
  (see there).
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, NamedTuple

import rclpy
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import NotInitializedException
from rclpy.executors import SingleThreadedExecutor

from .params import describe, packaged_defaults
from .spin import enter_ros, spin_until_stopped, stopping

__all__ = [
    "NodeBase",
    "Param",
    "declare_parameters",
    "defaults",
    "guarded",
    "plain",
    "quiet_pub",
    "quiet_sub",
    "run",
]


class Param(NamedTuple):
    """One parameter of a node.  Its type is the type of ``default`` (bool, int, float,
    str or a list of one of them); ``range`` is ``(low, high)`` for a number (an integer
    range for an int default, a floating-point one for a float), None for none."""

    name: str
    default: Any
    description: str
    range: tuple | None = None
    read_only: bool = False
    constraints: str = ""

    def descriptor(self):
        """The ``rcl_interfaces/ParameterDescriptor`` of this parameter."""
        bounds = {}
        if self.range is not None:
            kind = "integer" if isinstance(self.default, int) else "floating"
            bounds[kind] = self.range
        return describe(
            self.description, read_only=self.read_only, constraints=self.constraints, **bounds
        )


def defaults(table) -> dict:
    """``{name: default}`` of a parameter table, in its order."""
    return {p.name: p.default for p in table}


def plain(value):
    """A parameter value as plain Python (array.array and tuples become lists)."""
    if value is None:
        return []
    if isinstance(value, (str, bool, int, float)):
        return value
    return list(value)


def declare_parameters(node, table, config: str) -> dict:
    """Declare every parameter of ``table`` on ``node``, the values of
    ``config/<config>.yaml`` (when found) replacing the table's defaults, and return
    ``{name: plain value}`` as the node now has them (overrides from the command line or
    ``parameter_overrides`` included).  Keys of the file that the table does not have
    are ignored."""
    packaged = packaged_defaults(config)
    for p in table:
        node.declare_parameter(p.name, packaged.get(p.name, p.default), p.descriptor())
    return {p.name: plain(node.get_parameter(p.name).value) for p in table}


def quiet_pub() -> PublisherEventCallbacks:
    """No QoS event handlers.  rclpy's default handlers (a warning on incompatible QoS or
    type) are waitables that its Python executor visits on every wake-up: measured in one
    process, they added about 40 % to the CPU time of a command round trip.  The solver's
    diagnostics report unmatched peers instead."""
    return PublisherEventCallbacks(use_default_callbacks=False)


def quiet_sub() -> SubscriptionEventCallbacks:
    """See :func:`quiet_pub`."""
    return SubscriptionEventCallbacks(use_default_callbacks=False)


def guarded(kind: str):
    """Wrap a callback method so that no exception escapes into the executor: it goes to
    ``self._callback_failed(kind, exc)`` and the callback returns None.  While the
    context shuts down (SIGINT, SIGTERM) a failure is expected (publishing fails) and is
    not reported."""

    def decorate(fn):
        @functools.wraps(fn)
        def wrapper(self, *args):
            try:
                return fn(self, *args)
            except Exception as exc:  # noqa: BLE001 -- a callback must never raise
                if self.context.ok():
                    self._callback_failed(kind, exc)
                return None

        return wrapper

    return decorate


class NodeBase:
    """Mixin for the project's nodes (``class X(NodeBase, Node)``): quiet publishers and
    the counter of the failures of :func:`guarded` callbacks."""

    #: Seconds between two log lines about a failing callback.
    CALLBACK_THROTTLE_S = 1.0
    callback_errors = 0

    def create_publisher(self, *args, **kwargs):
        """``Node.create_publisher`` without QoS event handlers unless given (this also
        covers the ``/parameter_events`` publisher that ``Node.__init__`` makes)."""
        kwargs.setdefault("event_callbacks", quiet_pub())
        return super().create_publisher(*args, **kwargs)

    def _callback_failed(self, kind: str, exc: Exception) -> None:
        """Count and log (throttled) an exception caught by :func:`guarded`."""
        self.callback_errors += 1
        self.get_logger().error(
            f"{kind} callback failed: {exc!r}", throttle_duration_sec=self.CALLBACK_THROTTLE_S
        )


def _stopped(node) -> int:
    return 0


def run(
    name: str,
    make_node: Callable[[], Any],
    args=None,
    setup_errors: tuple = (ValueError,),
    setup_code: int = 1,
    stopped_code: Callable[[Any], int] = _stopped,
) -> int:
    """A node's console life: ``rclpy.init(args)``, ``make_node()`` on a
    SingleThreadedExecutor, spin until the node's ``finished`` future is done (if it has
    one) or the process is stopped, destroy the node, shut rclpy down.

    Returns the result of ``finished`` (the node's exit code) when the node finished,
    ``stopped_code(node)`` (``node`` None if it was not built yet; default 0) when
    SIGINT, SIGTERM or ``rclpy.shutdown`` stopped it, and ``setup_code`` when
    ``make_node`` raised one of ``setup_errors`` (bad parameters: the reason is printed
    as ``name: reason`` on stderr).  A stop always wins: a setup error, an rcl
    ``RuntimeError`` or rclpy's ``NotInitializedException`` while the context is already
    shut down or after a stop signal was seen (a signal in the middle of start-up) is a
    stop, and so is a ``KeyboardInterrupt`` wherever it lands (a second
    signal: the first one only shuts the context down, see :mod:`flrs_ros.spin`), also
    inside the handling of another error and during the teardown.  Any other error (the
    context still valid, no stop signal seen) is raised, after the teardown.

    ``spin()`` rather than a ``spin_once(timeout_sec=...)`` loop: the latter creates a
    timeout timer per call (measured 30 to 70 us more per command).
    """
    enter_ros()  # a stop signal from here on is recorded, not raised mid-start-up
    rclpy.init(args=args)
    started: list = []  # the node, once built: the teardown needs it whatever happens
    try:
        try:
            code = _start_and_spin(name, make_node, started, setup_errors, setup_code)
        except KeyboardInterrupt:
            # A second Ctrl-C during start-up (or a first one where on_stop_signal is not
            # the Python handler), also one that lands while an error is handled (rclpy's
            # handler shuts the context down first, so an rcl call fails, then Python's
            # raises KeyboardInterrupt wherever the handling has got to).
            code = None
        if code is None:
            code = stopped_code(started[0] if started else None)
    except KeyboardInterrupt:  # a second signal while the stop is being reported
        code = 0
    finally:
        _teardown(name, started[0] if started else None)
    return code


def _teardown(name: str, node) -> None:
    """Destroy ``node`` (if any), then shut rclpy down, each step whatever the other
    did: a node whose ``destroy_node`` fails after rclpy untracked it (its first step)
    still leaves the context shut down.  A second signal ends a step silently; an rcl
    error is reported on stderr as ``name: ...``."""
    steps = [("destroying the node", node.destroy_node)] if node is not None else []
    steps.append(("shutting rclpy down", rclpy.try_shutdown))
    for what, step in steps:
        try:
            step()
        except KeyboardInterrupt:  # a second signal during the teardown
            pass
        except RuntimeError as exc:  # (rclpy's RCLError derives from RuntimeError)
            print(f"{name}: {what} failed: {exc}", file=sys.stderr, flush=True)


def _start_and_spin(name, make_node, started: list, setup_errors, setup_code) -> int | None:
    """The part of :func:`run` between ``rclpy.init`` and the teardown: the node's exit
    code, ``setup_code``, or None when the process was stopped."""
    try:
        # The executor first: a signal that lands while the node starts (after "ready"
        # is logged, say) then finds every rcl object in place to be shut down.
        executor = SingleThreadedExecutor()
        node = make_node()
        started.append(node)
        executor.add_node(node)
        if not spin_until_stopped(executor, getattr(node, "finished", None)):
            return node.finished.result()
    except setup_errors as exc:
        # A start-up that failed because a signal shut the context down meanwhile is a
        # stop, not a bad parameter; so is one that failed after a stop signal was seen
        # (rclpy's thread may not have shut the context down yet).
        if not stopping():
            print(f"{name}: {exc}", file=sys.stderr, flush=True)
            return setup_code
    except (RuntimeError, NotInitializedException):
        # rcl refused a call during start-up (RCLError, or rclpy's NotInitializedException
        # from a node's constructor once the context is down): a stop, if a signal came
        if not stopping():
            raise
    return None

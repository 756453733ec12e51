"""flrs_ros.spin: a shutdown that lands in the middle of an rcl call is a stop, not a crash.

CI once caught the solver exiting 1 on SIGTERM: the signal shut the context down between
the executor's check and its ``WaitSet`` construction, which raised ``RCLError``.  These
tests put the shutdown inside a callback, just before an rcl call (a publish, as the
solver's timer does), deterministically, with a real rclpy context.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import Empty

from flrs_ros.spin import DEADLINE_EXIT, spin_until_stopped


class _ShutdownThenPublish(Node):
    """A timer that shuts the context down and then publishes: rcl refuses the publish."""

    def __init__(self, context):
        super().__init__("shutdown_then_publish", context=context)
        self.pub = self.create_publisher(Empty, "spin_test", 1)
        self.timer = self.create_timer(0.001, self._tick)
        self.context_ = context

    def _tick(self):
        self.context_.try_shutdown()
        self.pub.publish(Empty())  # raises: the publisher was destroyed with the context


def _executor_with(node_cls, context):
    executor = SingleThreadedExecutor(context=context)
    node = node_cls(context)
    executor.add_node(node)
    return executor, node


def test_without_the_helper_the_error_escapes(ros_context):
    """The scenario is real: rclpy raises (InvalidHandle, a RuntimeError) out of spin."""
    executor, node = _executor_with(_ShutdownThenPublish, ros_context)
    try:
        with pytest.raises(RuntimeError):
            executor.spin_once(timeout_sec=2.0)
        assert not ros_context.ok()
    finally:
        node.destroy_node()


def test_rcl_error_after_shutdown_is_a_stop_through_the_helper():
    context = rclpy.context.Context()
    rclpy.init(context=context)
    executor, node = _executor_with(_ShutdownThenPublish, context)
    try:
        assert spin_until_stopped(executor) is True
        assert not context.ok()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_future_variant_reports_a_stop_and_a_completion(ros_context):
    executor, node = _executor_with(_ShutdownThenPublish, ros_context)
    try:
        assert spin_until_stopped(executor, Future()) is True
    finally:
        node.destroy_node()

    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        done = Future()
        n = Node("completes", context=context)
        n.create_timer(0.001, lambda: done.set_result(7))
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(n)
        assert spin_until_stopped(executor, done) is False
        assert done.result() == 7
        n.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


class _Fails(Node):
    """A callback failing with a RuntimeError while the context is valid."""

    def __init__(self, context):
        super().__init__("fails", context=context)
        self.timer = self.create_timer(0.001, self._tick)

    def _tick(self):
        raise RuntimeError("a genuine failure")


def test_runtime_error_with_a_valid_context_is_raised(ros_context, monkeypatch):
    from flrs_ros import spin

    monkeypatch.setattr(spin, "_stop_signals", 0)  # no stop signal seen
    executor, node = _executor_with(_Fails, ros_context)
    try:
        with pytest.raises(RuntimeError, match="genuine"):
            spin_until_stopped(executor)
        assert ros_context.ok()
    finally:
        node.destroy_node()


def test_stop_signal_raises_only_before_ros_starts(monkeypatch):
    """prepare_kernels leaves on_stop_signal as the Python handler: it raises
    KeyboardInterrupt before ROS starts (here no enter_ros: a spin starts it too); once
    an executor has spun, a signal is rclpy's to handle and the first one must not
    raise (a KeyboardInterrupt landing in a Task's __del__ during teardown was printed
    as a traceback: CI caught it on a SIGINT to solver_node); a second one raises (the
    user insists)."""
    import io

    from flrs_ros import spin

    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(spin, "_ros_started", False)
    monkeypatch.setattr(spin, "_stop_signals", 0)
    # (not the stop deadline's thread and wakeup fd: they would outlive the test)
    monkeypatch.setattr(spin, "_start_stop_deadline", lambda: None)
    try:
        assert spin.prepare_kernels("test", stream=io.StringIO())
        handler = signal.getsignal(signal.SIGINT)
        assert handler is spin.on_stop_signal
        assert signal.getsignal(signal.SIGTERM) is spin.on_stop_signal
        with pytest.raises(KeyboardInterrupt):
            handler(signal.SIGINT, None)
        context = rclpy.Context()
        rclpy.init(context=context)
        executor = SingleThreadedExecutor(context=context)
        context.try_shutdown()
        assert spin_until_stopped(executor) is True
        assert spin._ros_started
        handler(signal.SIGTERM, None)  # no KeyboardInterrupt now
        with pytest.raises(KeyboardInterrupt):
            handler(signal.SIGINT, None)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def test_keyboard_interrupt_inside_message_conversion_escapes_as_runtime_error(ros_context):
    """Why the handler must not raise while spinning: CI caught load_generator_node
    exiting 1 on SIGINT with "RuntimeError: Unable to convert call argument '0' to Python
    object" out of spin.  A KeyboardInterrupt raised while rclpy converts a received
    message to Python (the message's field setters are Python code, where a Python-level
    signal handler runs) comes out of the executor as that RuntimeError, and rclpy's
    signal thread may not have shut the context down yet.  Here the setter raises it."""
    from std_msgs.msg import String

    node = Node("converts", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    got = []
    pub = node.create_publisher(String, "spin_convert_test", 10)
    node.create_subscription(String, "spin_convert_test", got.append, 10)
    real = String.data

    def interrupted(self, value):
        raise KeyboardInterrupt

    msg = String(data="x")
    try:
        String.data = real.setter(interrupted)
        pub.publish(msg)  # publishing reads the fields; taking sets them
        with pytest.raises(RuntimeError, match="Unable to convert"):
            for _ in range(200):
                executor.spin_once(timeout_sec=0.05)
        assert ros_context.ok() and not got
    finally:
        String.data = real
        node.destroy_node()


class _FailsAfterASignal(Node):
    """A stop signal seen by on_stop_signal, then rclpy failing before its own handler's
    shutdown of the context has happened (the race above)."""

    def __init__(self, context):
        super().__init__("fails_after_signal", context=context)
        self.timer = self.create_timer(0.001, self._tick)

    def _tick(self):
        from flrs_ros import spin

        spin.on_stop_signal(signal.SIGINT, None)
        raise RuntimeError("Unable to convert call argument '0' to Python object")


def test_a_stop_signal_after_enter_ros_is_recorded_not_raised(monkeypatch):
    """node_base.run calls enter_ros before rclpy.init: a first signal while the node is
    built is then recorded (CI caught a SIGINT landing halfway through an rclpy logger's
    __init__, whose __del__ then printed a traceback); before it, it raises."""
    from flrs_ros import spin

    monkeypatch.setattr(spin, "_ros_started", False)
    with pytest.raises(KeyboardInterrupt):
        spin.on_stop_signal(signal.SIGINT, None)
    assert spin._stop_signals == 0
    spin.enter_ros()
    spin.on_stop_signal(signal.SIGTERM, None)
    assert spin._stop_signals == 1
    with pytest.raises(KeyboardInterrupt):
        spin.on_stop_signal(signal.SIGINT, None)


def test_runtime_error_after_a_stop_signal_is_a_stop(ros_context, monkeypatch):
    from flrs_ros import spin

    monkeypatch.setattr(spin, "_stop_signals", 0)
    executor, node = _executor_with(_FailsAfterASignal, ros_context)
    try:
        assert spin_until_stopped(executor) is True
        assert ros_context.ok()  # the context was still valid: the signal decided
        assert spin._stop_signals == 1
    finally:
        node.destroy_node()


def _raise(error):
    raise error


def test_a_stop_signal_ends_a_spin_that_nothing_else_wakes(ros_context, monkeypatch):
    """The stop watch: a signal that only the Python-level handler saw (rclpy's wake-up of
    the wait lost; CI once saw an unconfigured solver wait 30 s after SIGINT) ends a spin
    on a node without timers of its own within a few STOP_CHECK_S, with the context still
    valid; the watch's timer is destroyed afterwards.  A spin without a signal goes on."""
    from flrs_ros import spin

    node = Node("idle", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    late = node.create_timer(10.0, lambda: _raise(AssertionError("the watch did not stop")))
    try:
        monkeypatch.setattr(spin, "_stop_signals", 0)
        done = Future()
        node.create_timer(3 * spin.STOP_CHECK_S, lambda: done.set_result(1))
        assert spin_until_stopped(executor, done) is False  # no signal: the ticks pass
        monkeypatch.setattr(spin, "_stop_signals", 1)
        t0 = time.monotonic()
        assert spin_until_stopped(executor) is True
        assert time.monotonic() - t0 < 8 * spin.STOP_CHECK_S
        assert ros_context.ok()
        assert len(list(node.timers)) == 2  # the test's two; no watch left behind
        node.destroy_timer(late)
    finally:
        node.destroy_node()


def test_a_context_shut_down_before_the_spin_is_a_stop_with_a_node():
    """The stop watch's timer cannot be made once the context is down: still a stop."""
    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = Node("late", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        context.try_shutdown()
        assert spin_until_stopped(executor) is True
    finally:
        rclpy.try_shutdown(context=context)


def test_the_stop_watch_leaves_no_task_behind(ros_context, monkeypatch):
    """The watch ends a spin with an Exception rclpy's task keeps (not a KeyboardInterrupt,
    which would leave the task pending in the executor); a later spin of the same
    executor finds no leftover task and its watch ends it again."""
    from flrs_ros import spin

    node = Node("twice", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        monkeypatch.setattr(spin, "_stop_signals", 1)
        for _ in range(2):
            assert spin_until_stopped(executor) is True
            assert not [t for t in executor._tasks if not t[0].done()]
        assert list(node.timers) == []
    finally:
        node.destroy_node()


# --------------------------------------------------------------------------------------
# the stop deadline: a process whose spin never returns after a stop signal still stops
# --------------------------------------------------------------------------------------
_DEADLINE_SCRIPT = """
import sys, threading, time
from flrs_ros import spin
spin.STOP_WAKE_S, spin.STOP_DEADLINE_S = 0.3, 1.5
spin.install_stop_handlers()
mode = sys.argv[1]
if mode == "late":  # the signal lands during start-up, which goes on past STOP_WAKE_S
    spin.enter_ros()
    print("spinning", flush=True)  # (the line the test waits for before signalling)
    while not spin._stop_signals:
        time.sleep(0.01)
    time.sleep(3 * spin.STOP_WAKE_S)
    mode = "stuck"
class Executor:  # no nodes (no stop watch); spin blocks as a lost rcl wake-up would
    woken = threading.Event()
    def get_nodes(self):
        return []
    def wake(self):
        print("wake() called", flush=True)
        if mode == "woken":
            self.woken.set()
    def spin(self):
        print("spinning", flush=True)
        while not self.woken.is_set():
            if mode == "returns" and spin._stop_signals:
                return
            time.sleep(0.01)
stopped = spin.spin_until_stopped(Executor())
print("spin returned", stopped, flush=True)
if mode == "returns":  # a long teardown (a load generator's summary): never cut short
    time.sleep(spin.STOP_DEADLINE_S + 1.0)
    print("teardown done", flush=True)
"""


def _stopped_after_sigint(child_env, mode):
    proc = subprocess.Popen(
        [sys.executable, "-c", _DEADLINE_SCRIPT, mode],
        env=child_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "spinning"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
        return proc.returncode, "spinning\n" + out, time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_spin_that_never_returns_after_a_stop_signal_ends_at_the_deadline(child_env):
    """The stop deadline: a spin still blocked STOP_DEADLINE_S after SIGINT (CI saw an
    unconfigured solver wait 30 s in rclpy's wait, stop watch or not) ends the process
    with exit code 0, saying so, with the Python stacks; woken first, in vain."""
    code, out, elapsed = _stopped_after_sigint(child_env, "stuck")
    assert code == 0, out
    assert "wake() called" in out and "waking the executor" in out, out
    assert DEADLINE_EXIT in out and "in spin" in out, out
    assert "spin returned" not in out, out
    assert 1.4 <= elapsed < 10.0, (elapsed, out)


def test_a_stop_signal_during_start_up_times_the_spin_that_follows(child_env):
    """A signal recorded during start-up (after enter_ros) that lasts past STOP_WAKE_S:
    the deadline watches the spin that begins afterwards, wakes it and ends the process
    at STOP_DEADLINE_S after its start (it used to find no executor and give up, leaving
    a blocked spin without a deadline)."""
    code, out, elapsed = _stopped_after_sigint(child_env, "late")
    assert code == 0, out
    assert "wake() called" in out and DEADLINE_EXIT in out, out
    assert "spin returned" not in out, out
    assert 0.9 + 1.4 <= elapsed < 15.0, (elapsed, out)


def test_a_spin_blocked_after_a_stop_signal_is_woken_first(child_env):
    """STOP_WAKE_S after the signal the deadline wakes the executor (its guard condition);
    a spin that then returns ends as a normal stop, well before the deadline."""
    code, out, elapsed = _stopped_after_sigint(child_env, "woken")
    assert code == 0, out
    assert "wake() called" in out and "spin returned True" in out, out
    assert "exiting now" not in out, out
    assert elapsed < 1.4, (elapsed, out)


def test_the_stop_deadline_never_cuts_the_teardown_after_a_spin(child_env):
    """A spin that returned on the signal is done with: the teardown after it runs past
    STOP_DEADLINE_S to its end, and nothing is woken."""
    code, out, elapsed = _stopped_after_sigint(child_env, "returns")
    assert code == 0, out
    assert "spin returned True" in out and "teardown done" in out, out
    assert "wake() called" not in out and "exiting now" not in out, out
    assert elapsed > 2.5, (elapsed, out)


def test_stopping_is_a_recorded_signal_or_a_context_shut_down(ros_context, monkeypatch):
    """``spin.stopping``: the one test of "a stop is under way" (start-up, spin and the
    solver's transitions): False on a live context with no signal; True once a signal
    is recorded, the context still up (rclpy's handler shuts it down a moment later);
    True on a context shut down without a signal; with no context, rclpy's default."""
    from flrs_ros import spin

    monkeypatch.setattr(spin, "_stop_signals", 0)
    assert spin.stopping(ros_context) is False
    monkeypatch.setattr(spin, "_stop_signals", 1)
    assert spin.stopping(ros_context) is True and ros_context.ok()
    monkeypatch.setattr(spin, "_stop_signals", 0)
    ros_context.try_shutdown()
    assert spin.stopping(ros_context) is True
    monkeypatch.setattr(rclpy, "ok", lambda: True)
    assert spin.stopping() is False  # (None: the default context, up)
    monkeypatch.setattr(rclpy, "ok", lambda: False)
    assert spin.stopping() is True

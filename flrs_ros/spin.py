"""Spinning a node's executor until it is done or the process is told to stop.

SIGINT and SIGTERM reach rclpy's own signal handlers, which shut the context down; the
executor then normally raises ``ExternalShutdownException`` (or returns, for
``spin_until_future_complete``).  But the signal can land between the executor's check
of the context and its next call into rcl, which then fails with ``RCLError`` ("the given
context is not valid ... rcl_shutdown() was called"), raised from ``WaitSet`` or from a
``publish`` in a callback.  That is a stop, not a failure: the nodes must exit with 0
whichever instant the signal picks.  An ``RCLError`` while the context is still valid is
a real failure and is raised.

The Python-level handler for both signals is :func:`on_stop_signal` (installed by
:func:`install_stop_handlers` before ``rclpy.init``, which chains rclpy's handlers in
front of it).  Until ROS starts (:func:`enter_ros`, called just before ``rclpy.init``) it
raises ``KeyboardInterrupt``: the imports and the kernels stop where they are.  From then
on it only records the signal: a ``KeyboardInterrupt`` raised wherever the interpreter
happens to be is not a stop but a crash there (inside rclpy's conversion of a received
message to Python it comes out of ``spin`` as "RuntimeError: Unable to convert call
argument '0' to Python object"; in a Task's ``__del__`` or halfway through an rclpy
logger's ``__init__`` while the node is built, it is printed as a traceback).  rclpy's
handler shuts the context down (from its own thread, a moment later), so the start-up's
next rcl call fails (``RCLError``, or rclpy's ``NotInitializedException`` from a node's
constructor), which :func:`flrs_ros.node_base.run` takes as a stop, as it takes a setup
error once a stop signal is seen; or the spin that follows ends at once.  A
second signal raises it anyway: the user insists.
"""

from __future__ import annotations

__all__ = [
    "enter_ros",
    "exit_now",
    "install_stop_handlers",
    "on_stop_signal",
    "prepare_kernels",
    "spin_until_stopped",
    "stop_seen",
    "stopping",
]

#: While an executor spins, a steady-clock timer checks this often [s] whether a stop
#: signal was seen (:func:`spin_until_stopped`).
STOP_CHECK_S = 0.25
#: True once ROS is starting in this process (:func:`enter_ros`, or a first spin): from
#: then on a stop signal is rclpy's to handle (it shuts the context down, and spin
#: returns), and :func:`on_stop_signal` no longer raises KeyboardInterrupt for the first one.
_ros_started = False
#: Stop signals (SIGINT, SIGTERM) seen by :func:`on_stop_signal` since ROS started.
_stop_signals = 0
#: The stop deadline (:func:`_stop_deadline`): an executor still spinning this long [s]
#: after a stop signal is woken (its guard condition triggered from another thread), and
#: the process still spinning STOP_DEADLINE_S after the signal ends at once, exit code 0.
STOP_WAKE_S = 1.0
STOP_DEADLINE_S = 10.0
#: What the stop deadline writes when it ends a process (the tests look for it).
DEADLINE_EXIT = "exiting now, without the ROS teardown"
#: The executor :func:`spin_until_stopped` spins, None while none does.
_spinning_executor = None
#: How many spins :func:`spin_until_stopped` has begun in this process.
_spins_started = 0
_deadline_started = False


def on_stop_signal(signum, frame):
    """The Python-level SIGINT/SIGTERM handler (see the module docstring)."""
    global _stop_signals
    if not _ros_started:
        raise KeyboardInterrupt
    _stop_signals += 1
    if _stop_signals > 1:
        raise KeyboardInterrupt


def stop_seen() -> bool:
    """True once :func:`on_stop_signal` has recorded a stop signal in this process."""
    return _stop_signals > 0


def stopping(context=None) -> bool:
    """True once a stop is under way in this process: a stop signal recorded
    (:func:`stop_seen`), or ``context`` shut down (rclpy's default context when None;
    rclpy's handler shuts it down from its own thread, a moment after the signal).  The
    one test of "a stop, not a failure" for the start-up, the spin and the transitions."""
    if _stop_signals:
        return True
    if context is None:
        import rclpy

        return not rclpy.ok()
    return not context.ok()


def enter_ros() -> None:
    """From now on :func:`on_stop_signal` records a first stop signal instead of raising
    ``KeyboardInterrupt``: call it just before ``rclpy.init`` (see the module docstring)."""
    global _ros_started
    _ros_started = True


def install_stop_handlers() -> None:
    """Make :func:`on_stop_signal` the Python-level handler of SIGINT and SIGTERM.

    Call it in the main thread before ``rclpy.init`` (rclpy's handlers, installed then,
    run first and chain to it); installed after, it would replace them.
    """
    import signal

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_stop_signal)
    _start_stop_deadline()


def _start_stop_deadline() -> None:
    """Start :func:`_stop_deadline` in a daemon thread, told of every stop signal by
    Python's wakeup file descriptor (written by the C-level handler the moment a signal
    lands, even while the main thread is blocked in rcl; once per process)."""
    import signal
    import socket
    import threading

    global _deadline_started
    if _deadline_started:
        return
    reader, writer = socket.socketpair()
    writer.setblocking(False)
    signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    threading.Thread(  # (it holds the writer too: the wakeup fd must stay open)
        target=_stop_deadline, args=(reader, writer), name="flrs-stop-deadline", daemon=True
    ).start()
    _deadline_started = True


def _stop_deadline(reader, writer) -> None:
    """After the first stop signal: if an executor still spins ``STOP_WAKE_S`` later, wake
    it; if one still spins ``STOP_DEADLINE_S`` after the signal, say so (with every
    thread's Python stack) and end the process with exit code 0 (:func:`exit_now`).  A
    spin that has returned is never cut short: the teardown after it (a load
    generator's summary) takes the time it takes.  A signal before the first spin (during
    start-up, where :func:`on_stop_signal` only records it) is timed from the moment that
    spin begins.  Why: docs/design.md, "solver_node: a lifecycle node with honest
    streams"."""
    import faulthandler
    import os
    import signal
    import sys
    import time

    stops = (signal.SIGINT, signal.SIGTERM)
    while True:
        data = reader.recv(64)  # one byte per signal caught, its number
        if not data:  # (closed: no more signals to learn of)
            return
        if any(b in stops for b in data):
            break
    if _spins_started == 0:
        while _spins_started == 0:  # start-up: the spin that follows is the one to watch
            time.sleep(0.05)
        if not stop_seen():  # (a signal before enter_ros: raised, not a recorded stop)
            return
    t0 = time.monotonic()
    name = os.path.basename(sys.argv[0]) or "python"
    time.sleep(STOP_WAKE_S)
    executor = _spinning_executor
    if executor is None:
        return
    sys.stderr.write(
        f"{name}: still spinning {STOP_WAKE_S:g} s after the stop signal; waking the executor\n"
    )
    try:
        executor.wake()
    except Exception:  # noqa: BLE001 -- its guard condition may be gone with the context
        pass
    time.sleep(max(0.0, STOP_DEADLINE_S - (time.monotonic() - t0)))
    if _spinning_executor is None:
        return
    sys.stderr.write(
        f"{name}: still spinning {STOP_DEADLINE_S:g} s after the stop signal (rclpy's wait "
        f"never returned); {DEADLINE_EXIT}. Python stacks:\n"
    )
    faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
    exit_now(0)


def spin_until_stopped(executor, future=None) -> bool:
    """Spin ``executor`` (until ``future`` is done, if given); True if stopped from outside.

    Returns False when ``future`` completed, True when the context was shut down
    (a signal, ``rclpy.shutdown``) or the user pressed Ctrl-C.  A ``RuntimeError`` is a
    stop when the context is down or a stop signal has been seen (rclpy's own handler
    shuts the context down from its thread, a moment later); any other error is raised.
    While it spins, a timer (:func:`_stop_watch`) ends the spin within ``STOP_CHECK_S``
    of a stop signal even when rclpy's wake-up of the executor's wait comes too early
    (before its shutdown of the context).  A stop signal seen once stays seen: a later
    spin in the process ends at the first tick.
    """
    from rclpy.executors import ExternalShutdownException

    global _ros_started, _spinning_executor, _spins_started
    _ros_started = True
    _spinning_executor = executor
    _spins_started += 1
    watch = None
    try:
        watch = _stop_watch(executor)  # (in the try: a context shut down already is a stop)
        if future is None:
            executor.spin()
        else:
            executor.spin_until_future_complete(future)
    except (KeyboardInterrupt, ExternalShutdownException):
        return True
    except RuntimeError:  # rclpy's RCLError derives from RuntimeError
        if not stopping(executor.context):
            raise
        return True
    finally:
        _spinning_executor = None
        if watch is not None:
            try:
                watch[0].destroy_timer(watch[1])
            except (RuntimeError, KeyboardInterrupt):  # the context is gone already
                pass
    return future is None or not future.done()


def _check_stop() -> None:
    """The stop watch's callback: a stop signal seen by :func:`on_stop_signal` ends the
    spin, as rclpy's ``ExternalShutdownException`` (an ``Exception``: rclpy's task keeps
    it and the executor re-raises it, where a ``KeyboardInterrupt`` would leave the task
    unfinished in the executor)."""
    if _stop_signals:
        from rclpy.executors import ExternalShutdownException

        raise ExternalShutdownException()


def _stop_watch(executor):
    """``(node, timer)``: a steady-clock timer of ``STOP_CHECK_S`` on the executor's first
    node, in a callback group of its own, or None when the executor has no node.  Its
    ticks make the executor's wait return, so that rclpy's own check after a wait sees a
    context a signal shut down, and :func:`_check_stop` a signal that only the
    Python-level handler saw (why a wait can miss the stop: docs/design.md, "solver_node:
    a lifecycle node with honest streams")."""
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.clock import Clock, ClockType

    nodes = executor.get_nodes()
    if not nodes:
        return None
    node = nodes[0]
    timer = node.create_timer(
        STOP_CHECK_S,
        _check_stop,
        callback_group=ReentrantCallbackGroup(),
        clock=Clock(clock_type=ClockType.STEADY_TIME),
    )
    return node, timer


def prepare_kernels(node_name: str, *, progress_every: float = 5.0, stream=None) -> bool:
    """Load or compile flrs_core's kernels before rclpy starts, saying so on ``stream``
    (stderr): one line before, one every ``progress_every`` s while it lasts, one after.

    The work runs in a daemon thread and this (main) thread waits, so that SIGINT and
    SIGTERM are handled within a fraction of a second even while LLVM compiles: the
    function then returns False at once, and the caller must leave with ``os._exit``
    (see :func:`exit_now`), since the compiling thread cannot be stopped.  numba writes
    each cache file whole (to a temporary name, then renamed), so an interrupted compile
    leaves no broken entry.  Afterwards :func:`on_stop_signal` handles SIGINT and SIGTERM
    (call this before ``rclpy.init``, so that rclpy's handlers run first and shut the
    context down).  Returns True when the kernels are ready; an error of the warm-up
    itself is raised.
    """
    import signal
    import sys
    import threading
    import time

    import flrs_core

    out = stream if stream is not None else sys.stderr

    def say(text):
        print(f"[INFO] [{node_name}]: {text}", file=out, flush=True)

    stop = threading.Event()
    done = threading.Event()
    failure = []

    def on_signal(signum, frame):
        stop.set()

    def work():
        try:
            flrs_core.warmup(progress=say)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            failure.append(exc)
        finally:
            done.set()

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    t0 = time.perf_counter()
    next_note = t0 + progress_every
    threading.Thread(target=work, name="flrs-kernels", daemon=True).start()
    while not done.wait(0.05):
        if stop.is_set():
            say("stopped while the kernels were being prepared")
            return False
        now = time.perf_counter()
        if now >= next_note:
            say(f"still preparing the kernels ({now - t0:.0f} s so far)")
            next_note = now + progress_every
    if stop.is_set():
        return False

    install_stop_handlers()
    if failure:
        raise failure[0]
    _, loaded, compiled = flrs_core.kernel_counts()
    say(
        f"kernels ready in {time.perf_counter() - t0:.1f} s "
        f"({compiled} compiled, {loaded} loaded from the cache)"
    )
    return True


def exit_now(code: int = 0) -> None:
    """Leave the process at once with ``code`` (streams flushed), skipping interpreter
    finalization: for a stop while a kernel compiles in another thread."""
    import os
    import sys

    for s in (sys.stdout, sys.stderr):
        try:
            s.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)

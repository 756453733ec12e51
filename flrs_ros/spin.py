"""Spinning a node's executor until it is done or the process is told to stop.

SIGINT and SIGTERM reach rclpy's own signal handlers, which shut the context down; the
executor then normally raises ``ExternalShutdownException`` (or returns, for
``spin_until_future_complete``).  But the signal can land between the executor's check
of the context and its next call into rcl, which then fails with ``RCLError`` ("the given
context is not valid ... rcl_shutdown() was called"), raised from ``WaitSet`` or from a
``publish`` in a callback.  That is a stop, not a failure: the nodes must exit with 0
whichever instant the signal picks.  An ``RCLError`` while the context is still valid is
a real failure and is raised.
"""

from __future__ import annotations

from rclpy.executors import ExternalShutdownException

__all__ = ["spin_until_stopped"]


def spin_until_stopped(executor, future=None) -> bool:
    """Spin ``executor`` (until ``future`` is done, if given); True if stopped from outside.

    Returns False when ``future`` completed, True when the context was shut down
    (a signal, ``rclpy.shutdown``) or the user pressed Ctrl-C.  Any other error is raised.
    """
    try:
        if future is None:
            executor.spin()
        else:
            executor.spin_until_future_complete(future)
    except (KeyboardInterrupt, ExternalShutdownException):
        return True
    except RuntimeError:  # rclpy's RCLError derives from RuntimeError
        if executor.context.ok():
            raise
        return True
    return future is None or not future.done()

"""solver_node's console entry point: how it ends when start-up meets a stop signal."""

from __future__ import annotations

import pytest
import rclpy

from flrs_ros import solver_node as sn


class _StoppedDuringConfigure:
    """What a SIGINT in the middle of on_configure does: rclpy's handler shuts the
    context down, an rcl call in on_configure fails, and the constructor's autostart
    reports a failed configure as ValueError."""

    def __init__(self):
        rclpy.shutdown()
        raise ValueError("configure failed: RCLError('the given context is not valid')")


class _BadParameters:
    def __init__(self):
        raise ValueError("configure failed: invalid parameters: publish_rate must be > 0")


def test_a_stop_during_configure_exits_zero(monkeypatch, capsys):
    monkeypatch.setattr(sn, "prepare_kernels", lambda name: True)
    monkeypatch.setattr(sn, "SolverNode", _StoppedDuringConfigure)
    assert sn.main(args=[]) == 0
    assert "solver_node:" not in capsys.readouterr().err
    assert not rclpy.ok()


def test_bad_parameters_still_exit_one_with_the_reason(monkeypatch, capsys):
    monkeypatch.setattr(sn, "prepare_kernels", lambda name: True)
    monkeypatch.setattr(sn, "SolverNode", _BadParameters)
    assert sn.main(args=[]) == 1
    assert "publish_rate must be > 0" in capsys.readouterr().err
    assert not rclpy.ok()


class _ContextGone:
    def __init__(self):
        raise RuntimeError("Failed to create lifecycle state machine: context is invalid")


def test_a_signal_landing_while_a_start_up_error_is_handled_exits_zero(
    monkeypatch, capsys, ok_interrupted_once
):
    """Seen in CI: SIGINT in the LifecycleNode constructor; rclpy's handler shut the
    context down (RCLError), and Python's KeyboardInterrupt then landed inside the
    ``except RuntimeError`` clause, which let it out as a traceback (exit -2)."""
    monkeypatch.setattr(sn, "prepare_kernels", lambda name: True)
    monkeypatch.setattr(sn, "SolverNode", _ContextGone)
    assert sn.main(args=[]) == 0
    assert ok_interrupted_once, "the error path was not taken"
    assert "Traceback" not in capsys.readouterr().err


class _Log:
    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(("info", text))

    def error(self, text):
        self.lines.append(("error", text))


def test_a_transition_failing_after_a_stop_signal_is_not_logged_as_an_error(solver, monkeypatch):
    """A first stop signal no longer raises into on_configure: its rcl errors reach
    ``_failed``, which must say the process is stopping, not report a failure; without a
    stop the same call is an ERROR."""
    from flrs_ros import spin

    node = solver()
    log = _Log()
    monkeypatch.setattr(node, "get_logger", lambda: log)
    monkeypatch.setattr(spin, "_stop_signals", 1)
    why = "RCLError('the given context is not valid')"
    node._failed("configure", why)
    assert log.lines == [("info", f"configure interrupted ({why}): the process is stopping")]
    assert "configure failed" in node._transition_error
    monkeypatch.setattr(spin, "_stop_signals", 0)
    node._failed("configure", "invalid parameters: publish_rate must be > 0")
    assert log.lines[-1] == (
        "error",
        "configure failed: invalid parameters: publish_rate must be > 0",
    )


@pytest.fixture(autouse=True)
def _no_context_left():
    yield
    rclpy.try_shutdown()

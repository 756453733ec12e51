"""The console entry points of load_generator_node and wrench_teleop_node (one
``flrs_ros.node_base.run`` with solver_node's): how they end when start-up fails or
meets a stop signal.  solver_node's own: test_solver_main.py."""

from __future__ import annotations

import signal
import time

import pytest
import rclpy
from rclpy.node import Node

from flrs_ros import load_generator_node as lg
from flrs_ros import spin
from flrs_ros import wrench_teleop_node as wt

NODES = [
    pytest.param(lg, "LoadGeneratorNode", "load_generator_node", id="load_generator"),
    pytest.param(wt, "WrenchTeleopNode", "wrench_teleop_node", id="wrench_teleop"),
]


class _ContextGone:
    def __init__(self, *args, **kwargs):
        raise RuntimeError("Failed to create node: context is invalid")


class _StoppedWhileChecking:
    """A SIGINT while the constructor runs: rclpy's handler shuts the context down and
    the constructor then fails on an rcl call, here reported as ValueError."""

    def __init__(self, *args, **kwargs):
        rclpy.shutdown()
        raise ValueError("the given context is not valid")


class _SignalledWhileBuilt(Node):
    """A SIGINT that lands while the node is being built, after rclpy.init: the
    Python-level handler runs in the middle of the constructor (here it is called there,
    without rclpy's handler, so the context stays valid and only the record stops the
    spin).  ``built`` says whether the constructor ran to its end."""

    built: list = []
    done = False
    records: list = []

    def __init__(self, *args, **kwargs):
        super().__init__("signalled_while_built")
        spin.on_stop_signal(signal.SIGINT, None)
        self.get_logger().get_child("after_the_signal")  # rclpy Python code, as in CI
        _SignalledWhileBuilt.built.append(True)


class _ShutDownBeforeTheNode(Node):
    """rclpy's signal thread shut the context down before the node's constructor ran:
    rclpy's Node raises NotInitializedException (an Exception, not a RuntimeError)."""

    def __init__(self, *args, **kwargs):
        rclpy.shutdown()
        super().__init__("too_late")


class _SignalledThenBadParameters:
    """A stop signal recorded while the context is still valid (rclpy's thread has not
    shut it down yet), then the constructor's parameter check fails."""

    def __init__(self, *args, **kwargs):
        spin.on_stop_signal(signal.SIGINT, None)
        raise ValueError("rate must be a finite number > 0, got -1.0")


class _SignalledThenRclError:
    def __init__(self, *args, **kwargs):
        spin.on_stop_signal(signal.SIGTERM, None)
        raise RuntimeError("the given context is not valid")


class _BadParameters:
    def __init__(self, *args, **kwargs):
        raise ValueError("rate must be a finite number > 0, got -1.0")


@pytest.mark.parametrize("module, cls, name", NODES)
def test_a_signal_landing_while_a_start_up_error_is_handled_exits_zero(
    module, cls, name, monkeypatch, capsys, ok_interrupted_once
):
    monkeypatch.setattr(module, cls, _ContextGone)
    assert module.main(args=[]) == 0
    assert ok_interrupted_once, "the error path was not taken"
    out, err = capsys.readouterr()
    assert "Traceback" not in err and f"{name}:" not in err
    assert not rclpy.ok()


@pytest.mark.parametrize("module, cls, name", NODES)
def test_a_stop_during_start_up_is_not_a_setup_error(module, cls, name, monkeypatch, capsys):
    monkeypatch.setattr(module, cls, _StoppedWhileChecking)
    assert module.main(args=[]) == 0
    assert f"{name}:" not in capsys.readouterr().err


@pytest.mark.parametrize("module, cls, name", NODES)
def test_a_first_signal_while_the_node_is_built_lets_the_start_up_finish(
    module, cls, name, monkeypatch, capsys
):
    """The first stop signal after rclpy.init does not raise into the start-up: the node
    is built to its end, the spin that follows ends at the stop watch's first tick, and
    the process exits 0 without a traceback."""
    monkeypatch.setattr(spin, "_ros_started", False)  # (no signal seen: conftest)
    monkeypatch.setattr(module, cls, _SignalledWhileBuilt)
    monkeypatch.setattr(_SignalledWhileBuilt, "built", [])
    t0 = time.monotonic()
    assert module.main(args=[]) == 0
    assert _SignalledWhileBuilt.built == [True], "the signal raised into the start-up"
    assert spin._stop_signals == 1
    assert time.monotonic() - t0 < 20.0  # (the stop watch's first ticks; a miss hangs)
    assert "Traceback" not in capsys.readouterr().err
    assert not rclpy.ok()


@pytest.mark.parametrize("module, cls, name", NODES)
@pytest.mark.parametrize(
    "make", [_ShutDownBeforeTheNode, _SignalledThenBadParameters, _SignalledThenRclError]
)
def test_any_start_up_error_after_a_stop_is_a_stop(module, cls, name, make, monkeypatch, capsys):
    """A stop always wins: rclpy's NotInitializedException from a node made after the
    context went down, and a bad parameter or an rcl error after a stop signal was
    recorded (the context still valid), each exit 0 without the setup error's message."""
    monkeypatch.setattr(spin, "_ros_started", False)  # (no signal seen: conftest)
    monkeypatch.setattr(module, cls, make)
    assert module.main(args=[]) == 0
    err = capsys.readouterr().err
    assert f"{name}:" not in err and "Traceback" not in err
    assert not rclpy.ok()


@pytest.mark.parametrize("module, cls, name", NODES)
def test_bad_parameters_exit_two_with_the_reason(module, cls, name, monkeypatch, capsys):
    monkeypatch.setattr(module, cls, _BadParameters)
    assert module.main(args=[]) == module.EXIT_SETUP == 2
    assert f"{name}: rate must be a finite number > 0" in capsys.readouterr().err
    assert not rclpy.ok()


def test_the_load_generator_stopped_before_sending_says_so(
    monkeypatch, capsys, ok_interrupted_once
):
    monkeypatch.setattr(lg, "LoadGeneratorNode", _ContextGone)
    assert lg.main(args=[]) == 0
    assert "stopped before any command was sent" in capsys.readouterr().out


def test_a_second_signal_while_the_stop_is_reported_exits_zero(monkeypatch):
    monkeypatch.setattr(lg, "LoadGeneratorNode", _StoppedWhileChecking)

    def interrupted(node):
        raise KeyboardInterrupt

    monkeypatch.setattr(lg, "_stopped", interrupted)
    assert lg.main(args=[]) == 0


@pytest.mark.parametrize("module, cls, name", NODES)
def test_an_rcl_error_with_the_context_valid_is_raised_after_the_teardown(
    module, cls, name, monkeypatch
):
    monkeypatch.setattr(module, cls, _ContextGone)
    with pytest.raises(RuntimeError, match="context is invalid"):
        module.main(args=[])
    assert not rclpy.ok(), "rclpy was left initialized"


def test_a_signal_in_main_outside_run_exits_zero(monkeypatch):
    """The console entry catches a KeyboardInterrupt out of ``main`` itself too: one that
    lands between the kernels' preparation and node_base.run's ``enter_ros`` (the
    handler still raises there) is a stop, exit 0, not a traceback."""
    import sys
    import types

    from flrs_ros import entry

    def main():
        raise KeyboardInterrupt

    fake = types.ModuleType("flrs_fake_node")
    fake.main = main
    monkeypatch.setitem(sys.modules, "flrs_fake_node", fake)
    monkeypatch.setattr(entry, "install_stop_handlers", lambda: None)  # (process-wide)
    assert entry._run("flrs_fake_node") == 0


class _FailsToGo(_SignalledWhileBuilt):
    """A node stopped at once (a signal recorded while it was built) whose destroy_node
    raises an rcl error where rclpy's would if rcl could not destroy an entity: after it
    untracked the node from its context."""

    made: list = []

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        _FailsToGo.made.append(self)

    def destroy_node(self):
        self.context.untrack_node(self)
        raise RuntimeError("Failed to destroy the node's publisher")


@pytest.mark.parametrize("module, cls, name", NODES)
def test_a_node_that_fails_to_go_still_leaves_rclpy_shut_down(
    module, cls, name, monkeypatch, capsys
):
    monkeypatch.setattr(spin, "_ros_started", False)  # (no signal seen: conftest)
    monkeypatch.setattr(module, cls, _FailsToGo)
    monkeypatch.setattr(_FailsToGo, "made", [])
    monkeypatch.setattr(_SignalledWhileBuilt, "built", [])
    try:
        assert module.main(args=[]) == 0
        assert not rclpy.ok(), "the node's failed teardown left rclpy initialized"
        err = capsys.readouterr().err
        assert f"{name}: destroying the node failed: Failed to destroy" in err, err
        assert "Traceback" not in err
    finally:
        for node in _FailsToGo.made:
            Node.destroy_node(node)


@pytest.fixture(autouse=True)
def _no_context_left():
    yield
    rclpy.try_shutdown()

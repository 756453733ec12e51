"""wrench_teleop_node without a person: a Joy publisher for the joystick mode, a
pseudo-terminal for the keyboard mode (in this process, and the console script as a
child process).  Waits are for conditions, with deadlines sized for a busy machine."""

from __future__ import annotations

import io
import math
import os
import select
import signal
import subprocess
import termios
import time

import pytest
from conftest import WAIT_S, stamp_ns
from geometry_msgs.msg import WrenchStamped
from procs import START_S, STOP_S, node_command, ros_args
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Joy

from flrs_ros import qos
from flrs_ros import wrench_teleop_node as wt

pytestmark = pytest.mark.timeout(4 * WAIT_S)


def _components(msg: WrenchStamped) -> list:
    f, t = msg.wrench.force, msg.wrench.torque
    return [f.x, f.y, f.z, t.x, t.y, t.z]


# --------------------------------------------------------------------------------------
# The logic without ROS
# --------------------------------------------------------------------------------------


def test_joy_wrench_maps_axes_with_scales_only_while_the_deadman_is_held():
    mapping, scales = [1, 0, 4, -1, 2, 3], [5.0, 4.0, 3.0, 0.5, 0.25, 0.125]
    axes = [0.5, -1.0, 0.2, 0.8, 1.0]
    held, released = [0, 0, 0, 0, 1], [0, 0, 0, 0, 0]
    w, problem = wt.joy_wrench(axes, held, mapping, scales, 4)
    assert problem is None
    assert w == pytest.approx([-5.0, 2.0, 3.0, 0.0, 0.05, 0.1])
    assert all(type(v) is float for v in w)
    assert wt.joy_wrench(axes, released, mapping, scales, 4) == ([0.0] * 6, None)
    # No such deadman button: zero, and the problem is named.
    w, problem = wt.joy_wrench(axes, [1, 1], mapping, scales, 4)
    assert w == [0.0] * 6 and "deadman button 4" in problem
    # A mapped axis the joystick lacks counts as 0, and is named.
    w, problem = wt.joy_wrench(axes[:3], held, mapping, scales, 4)
    assert w == pytest.approx([-5.0, 2.0, 0.0, 0.0, 0.05, 0.0]) and "no axis 4, 3" in problem
    # A non-finite axis reading never becomes a wrench: one makes the whole of it zero.
    w, _ = wt.joy_wrench([math.nan] * 5, held, mapping, scales, 4)
    assert w == [0.0] * 6
    w, problem = wt.joy_wrench([0.5, -1.0, 0.2, math.inf, 1.0], held, mapping, scales, 4)
    assert w == [0.0] * 6 and "axis 3 (inf) is not finite" in problem


def test_joy_wrench_is_clamped_to_the_limits_as_the_keyboard_is():
    mapping, scales = [0, 1, 2, 3, 4, 5], [50.0, 5.0, 1e308, 5.0, 0.5, -1e308]
    axes = [1.0, -1.0, 1e10, -1.0, 0.1, 1e10]  # 1e308 * 1e10 overflows to inf
    w, _ = wt.joy_wrench(axes, [1], mapping, scales, 0, max_force=10.0, max_torque=1.0)
    assert w == pytest.approx([10.0, -5.0, 10.0, -1.0, 0.05, -1.0])
    assert all(type(v) is float and math.isfinite(v) for v in w)


def test_joy_mode_publishes_no_more_than_max_force_and_max_torque(teleop):
    node, probe, spin_until = teleop(
        mode="joy",
        rate=50.0,
        max_force=2.0,
        max_torque=0.1,
        joy__axes=[0, 1, -1, 2, -1, -1],
        joy__scales=[5.0, 5.0, 5.0, 0.5, 0.5, 0.5],
        joy__deadman_button=0,
    )
    assert spin_until(lambda: probe.joy_pub.get_subscription_count() > 0)
    probe.joy([1.0, -0.2, -1.0], [1])
    want = [2.0, -1.0, 0.0, -0.1, 0.0, 0.0]
    assert spin_until(
        lambda: bool(probe.wrenches) and _components(probe.wrenches[-1]) == pytest.approx(want)
    ), _components(probe.wrenches[-1]) if probe.wrenches else None


def test_keyboard_steps_clamps_scales_zeroes_and_quits():
    kb = wt.KeyboardTeleop(
        force_step=0.5, torque_step=0.1, step_factor=2.0, max_force=1.2, max_torque=1.0
    )
    for key in "qqwdo":
        assert kb.press(key)
    assert kb.wrench == pytest.approx([1.0, 0.5, -0.5, 0.0, 0.0, 0.1])
    assert kb.press("q") and kb.wrench[0] == pytest.approx(1.2)  # clamped at max_force
    assert kb.press("s") and kb.wrench[1] == 0.0  # exactly zero, not 1e-17
    assert kb.press("+") and kb.force_step == 1.0 and kb.torque_step == pytest.approx(0.2)
    assert kb.press("j") and kb.wrench[3] == pytest.approx(-0.2)
    assert kb.press("-") and kb.force_step == 0.5
    assert kb.press("E") and kb.wrench[2] == 0.0  # upper case works as lower case
    assert not kb.press("z")  # not a key: nothing changes
    assert "step 0.5 N" in kb.line() and "+1.200" in kb.line()
    assert kb.press(" ") and kb.wrench == [0.0] * 6
    kb.press("q")
    assert kb.press("x") and kb.quit and kb.wrench == [0.0] * 6


def test_check_parameters_names_what_is_wrong():
    assert wt.check_parameters(dict(wt.DEFAULTS)) is None
    for name, value, words in [
        ("mode", "mouse", "mode 'mouse'"),
        ("force_step", 0.0, "force_step"),
        ("step_factor", 1.0, "step_factor"),
        ("joy.axes", [0, 1, 2], "joy.axes"),
        ("joy.axes", [0, 1, 2, 3, 4, -2], "joy.axes"),
        ("joy.scales", [1.0] * 5 + [math.inf], "joy.scales"),
    ]:
        p = dict(wt.DEFAULTS, **{name: value})
        reason = wt.check_parameters(p)
        assert reason is not None and words in reason, (name, reason)


# --------------------------------------------------------------------------------------
# Joystick mode in one process
# --------------------------------------------------------------------------------------


class JoyProbe(Node):
    """The joystick driver and the solver: publishes Joy, records every wrench."""

    def __init__(self, context):
        super().__init__("joy_probe", context=context)
        self.joy_pub = self.create_publisher(Joy, "joy", qos.reliable(10))
        self.wrenches = []
        self.create_subscription(WrenchStamped, "wrench", self.wrenches.append, qos.reliable(5000))

    def joy(self, axes, buttons) -> int:
        msg = Joy()
        ns = self.get_clock().now().nanoseconds
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.axes = [float(a) for a in axes]
        msg.buttons = [int(b) for b in buttons]
        self.joy_pub.publish(msg)
        return ns


@pytest.fixture
def teleop(ros_context):
    """Factory: ``teleop(**parameters)`` -> (node, probe, spin_until)."""
    made = []

    def make(stdin_fd=None, **params):
        node = wt.WrenchTeleopNode(
            context=ros_context,
            stdin_fd=stdin_fd,
            stdout=io.StringIO(),
            parameter_overrides=[
                Parameter(k.replace("__", "."), value=v) for k, v in params.items()
            ],
        )
        probe = JoyProbe(ros_context)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(node)
        executor.add_node(probe)
        made.append((executor, node, probe))

        def spin_until(predicate, timeout=WAIT_S):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                if predicate():
                    return True
                executor.spin_once(timeout_sec=0.01)
            return bool(predicate())

        return node, probe, spin_until

    yield make
    for executor, node, probe in made:
        executor.shutdown()
        node.close()
        probe.destroy_node()
        node.destroy_node()


def test_joy_mode_deadman_release_and_silence_give_zero(teleop):
    node, probe, spin_until = teleop(
        mode="joy",
        rate=50.0,
        frame_id="palm",
        joy__axes=[1, 0, 2, -1, -1, 3],
        joy__scales=[5.0, 4.0, 3.0, 0.5, 0.5, 0.5],
        joy__deadman_button=2,
        joy__timeout=0.5,
    )
    assert spin_until(
        lambda: probe.joy_pub.get_subscription_count() > 0 and len(probe.wrenches) >= 3
    ), "no wrench stream from the teleop"
    # Before any Joy message: zero, stamped, in the frame asked for.
    first = probe.wrenches[0]
    assert _components(first) == [0.0] * 6 and first.header.frame_id == "palm"
    assert stamp_ns(first.header.stamp) > 0

    held = [0, 0, 1]
    expected = [-5.0, 1.0, 0.6, 0.0, 0.0, 0.25]

    def latest_is(values):
        return lambda: (
            bool(probe.wrenches) and _components(probe.wrenches[-1]) == pytest.approx(values)
        )

    probe.joy([0.25, -1.0, 0.2, 0.5], held)
    assert spin_until(latest_is(expected)), _components(probe.wrenches[-1])

    # Released: zero from the next tick on.
    probe.joy([0.25, -1.0, 0.2, 0.5], [0, 0, 0])
    assert spin_until(latest_is([0.0] * 6)), _components(probe.wrenches[-1])

    # Held again, then the joystick goes silent: zero once joy.timeout has passed (by the
    # teleop's own stamps), the held wrench until then.
    start = len(probe.wrenches)
    last_joy_ns = probe.joy([0.25, -1.0, 0.2, 0.5], held)
    assert spin_until(latest_is(expected))
    assert spin_until(latest_is([0.0] * 6)), "no zero wrench after the joystick went silent"
    later = probe.wrenches[start:]
    k = next(i for i, m in enumerate(later) if _components(m) == pytest.approx(expected))
    z = next(i for i in range(k, len(later)) if _components(later[i]) == [0.0] * 6)
    assert stamp_ns(later[z].header.stamp) - last_joy_ns >= 0.5e9, "zeroed before joy.timeout"
    assert all(_components(m) == pytest.approx(expected) for m in later[k:z])
    # Stamps only grow; every value published is finite.
    stamps = [stamp_ns(m.header.stamp) for m in probe.wrenches]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert all(math.isfinite(v) for m in probe.wrenches for v in _components(m))
    # Heard again: the wrench comes back.
    probe.joy([0.0, 0.0, 0.0, 1.0], held)
    assert spin_until(latest_is([0.0, 0.0, 0.0, 0.0, 0.0, 0.5]))


def test_joy_mode_survives_bad_joy_messages_and_errors(teleop, monkeypatch, capfd):
    node, probe, spin_until = teleop(
        mode="joy",
        rate=50.0,
        joy__deadman_button=1,
        joy__axes=[0, 1, -1, -1, -1, 2],
        joy__scales=[5.0, 5.0, 5.0, 0.5, 0.5, 0.5],
    )
    assert spin_until(lambda: probe.joy_pub.get_subscription_count() > 0)
    good, expected = [0.5, -0.5, 1.0], [2.5, -2.5, 0.0, 0.0, 0.0, 0.5]

    def latest_is(values):
        return lambda: (
            bool(probe.wrenches) and _components(probe.wrenches[-1]) == pytest.approx(values)
        )

    def still_publishing():
        count = len(probe.wrenches)
        return spin_until(lambda: len(probe.wrenches) > count + 2)

    real = wt.joy_wrench

    def broken(axes, *args, **kwargs):  # an unexpected error on a marked message
        if len(axes) and axes[0] == 0.125:
            raise RuntimeError("driver says no")
        return real(axes, *args, **kwargs)

    monkeypatch.setattr(wt, "joy_wrench", broken)
    bad = [
        ([math.nan, -0.5, 1.0], [0, 1]),  # NaN on a mapped axis
        ([0.5, math.inf, 1.0], [0, 1]),  # infinite
        ([3.0e38, -3.0e38, 3.0e38], [0, 1]),  # huge: clamped, not lost
        ([0.5], [0, 1]),  # too few axes
        (good, [1]),  # too few buttons: no deadman
        ([0.125, 0.0, 0.0], [0, 1]),
    ]  # an error inside the callback
    wants = [
        [0.0] * 6,
        [0.0] * 6,
        [10.0, -10.0, 0.0, 0.0, 0.0, 1.0],
        [2.5, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0] * 6,
        [0.0] * 6,
    ]
    for (axes, buttons), want in zip(bad, wants):
        probe.joy(good, [0, 1])
        assert spin_until(latest_is(expected)), _components(probe.wrenches[-1])
        probe.joy(axes, buttons)
        assert spin_until(latest_is(want)), (axes, _components(probe.wrenches[-1]))
        assert still_publishing(), f"the stream stopped after {axes}, {buttons}"
    assert node.callback_errors == 1
    probe.joy(good, [0, 1])  # good messages again: the wrench comes back
    assert spin_until(latest_is(expected))
    assert all(math.isfinite(v) for m in probe.wrenches for v in _components(m))
    out, err = capfd.readouterr()
    text = out + err
    assert (
        "joy callback failed, publishing a zero wrench: RuntimeError('driver says no')" in text
    ), text
    assert "is not finite: zero wrench" in text and "no axis 1, 2" in text, text


def test_keyboard_mode_survives_an_error_reading_the_terminal(teleop, pty_pair, capfd):
    master, slave = pty_pair
    node, probe, spin_until = teleop(mode="keyboard", rate=50.0, force_step=0.5, stdin_fd=slave)

    def latest_is(values):
        return lambda: (
            bool(probe.wrenches) and _components(probe.wrenches[-1]) == pytest.approx(values)
        )

    os.write(master, b"qq")
    assert spin_until(latest_is([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    real_read, failures = node._terminal.read, []

    def eio():
        failures.append(1)
        raise OSError(5, "Input/output error")

    node._terminal.read = eio
    assert spin_until(lambda: len(failures) >= 3 and latest_is([0.0] * 6)())
    count = len(probe.wrenches)
    assert spin_until(lambda: len(probe.wrenches) > count + 2), "the stream stopped"
    assert not node.finished.done()
    node._terminal.read = real_read  # the terminal is back: keys work again, from zero
    os.write(master, b"w")
    assert spin_until(latest_is([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
    out, err = capfd.readouterr()
    lines = [x for x in (out + err).splitlines() if "keyboard callback failed" in x]
    assert lines and len(lines) < len(failures), "not throttled"
    assert "Input/output error" in lines[0]


def test_joy_mode_publishes_the_release_at_once_not_at_the_next_tick(teleop):
    period = 10.0  # rate 0.1 Hz: the first tick is 10 s after the node was made
    made_ns = time.time_ns()  # before the node and its timer (ROS time is system time)
    node, probe, spin_until = teleop(
        mode="joy", rate=1.0 / period, joy__deadman_button=0, joy__axes=[0, -1, -1, -1, -1, -1]
    )
    assert spin_until(lambda: probe.joy_pub.get_subscription_count() > 0)
    probe.joy([1.0], [1])
    assert spin_until(lambda: node.wrench[0] != 0.0), "the held Joy was not taken"
    probe.joy([1.0], [0])
    assert spin_until(lambda: bool(probe.wrenches)), "nothing published on release"
    first = probe.wrenches[0]
    assert _components(first) == [0.0] * 6
    assert stamp_ns(first.header.stamp) < made_ns + period * 1e9, "published at a tick"


def test_a_late_tick_makes_up_the_missed_periods(teleop, monkeypatch):
    node, probe, spin_until = teleop(mode="joy", rate=50.0)
    node._timer.cancel()  # ticks by hand, on a clock of the test's own
    assert spin_until(lambda: node._pub.get_subscription_count() > 0)
    now = [node._tick0_ns]
    monkeypatch.setattr(wt.time, "monotonic_ns", lambda: now[0])
    period = node._period_ns
    count = node.published
    now[0] += int(3.5 * period)  # three periods due, one tick came
    node._on_tick()
    assert node.published == count + 3 and node.ticks_made_up == 2
    now[0] += int(0.6 * period)  # the fourth period
    node._on_tick()
    assert node.published == count + 4
    now[0] += 100 * period  # a long stall: at most MAX_CATCH_UP more, the rest dropped
    node._on_tick()
    assert node.published == count + 4 + 1 + wt.MAX_CATCH_UP
    assert spin_until(lambda: len(probe.wrenches) >= node.published)
    stamps = [stamp_ns(m.header.stamp) for m in probe.wrenches]
    assert all(b > a for a, b in zip(stamps, stamps[1:])), "stamps not strictly increasing"


def test_runtime_parameters_are_checked_with_a_reason(teleop):
    node, _, _ = teleop(mode="joy")
    result = node.set_parameters([Parameter("joy.scales", value=[1.0] * 5)])[0]
    assert not result.successful and "6 finite numbers" in result.reason
    result = node.set_parameters([Parameter("joy.scales", value=[2.0] * 6)])[0]
    assert result.successful and node.p["joy.scales"] == [2.0] * 6
    result = node.set_parameters([Parameter("rate", value=10.0)])[0]
    assert not result.successful  # read-only


def test_bad_start_parameters_are_refused(ros_context):
    with pytest.raises(ValueError, match="joy.axes"):
        wt.WrenchTeleopNode(
            context=ros_context,
            parameter_overrides=[
                Parameter("mode", value="joy"),
                Parameter("joy.axes", value=[0, 1]),
            ],
        )


# --------------------------------------------------------------------------------------
# Keyboard mode through a pseudo-terminal
# --------------------------------------------------------------------------------------


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    yield master, slave
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


def test_keyboard_mode_in_a_pty(teleop, pty_pair):
    master, slave = pty_pair
    before = termios.tcgetattr(slave)
    # The node reads keys from the pty's slave side, as it would from a terminal.
    node, probe, spin_until = teleop(
        mode="keyboard", rate=50.0, force_step=0.5, torque_step=0.05, stdin_fd=slave
    )
    out = node._out
    assert "q/a" in out.getvalue()  # the help, printed at start
    lflag = termios.tcgetattr(slave)[3]
    assert not lflag & termios.ECHO and not lflag & termios.ICANON, "not in cbreak mode"
    assert spin_until(lambda: len(probe.wrenches) >= 1)

    def latest_is(values):
        return lambda: (
            bool(probe.wrenches) and _components(probe.wrenches[-1]) == pytest.approx(values)
        )

    os.write(master, b"qqdo")
    assert spin_until(latest_is([1.0, 0.0, -0.5, 0.0, 0.0, 0.05])), out.getvalue()
    os.write(master, b"+w")
    assert spin_until(latest_is([1.0, 1.0, -0.5, 0.0, 0.0, 0.05])), out.getvalue()
    assert "step 1 N, 0.1 N m" in out.getvalue()
    os.write(master, b" ")
    assert spin_until(latest_is([0.0] * 6))
    os.write(master, b"e")
    assert spin_until(latest_is([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    lines = out.getvalue().splitlines()
    assert any("+1.000" in line and "force [N]" in line for line in lines)
    # Quit: a zero wrench goes out before the node says so and stops publishing.
    os.write(master, b"x")
    assert spin_until(lambda: node.finished.done()), out.getvalue()
    assert spin_until(latest_is([0.0] * 6))
    assert "quit" in out.getvalue()
    count = node.published
    spin_until(lambda: False, timeout=0.3)
    assert node.published == count, "still publishing after quit"
    node.close()
    assert termios.tcgetattr(slave) == before, "terminal not restored"


def test_keyboard_mode_needs_a_terminal(ros_context, tmp_path):
    with open(tmp_path / "not-a-tty", "w+") as fh:
        with pytest.raises(ValueError, match="terminal"):
            wt.WrenchTeleopNode(context=ros_context, stdin_fd=fh.fileno())


def _read_until(fd: int, text: list, needle: str, timeout: float) -> bool:
    """Read the pty's master side into ``text`` until ``needle`` appears."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if needle in "".join(text):
            return True
        ready, _, _ = select.select([fd], [], [], 0.1)
        if ready:
            try:
                data = os.read(fd, 4096)
            except OSError:  # the child closed the slave side
                break
            text.append(data.decode("utf-8", errors="replace"))
    return needle in "".join(text)


@pytest.mark.slow
@pytest.mark.timeout(START_S + 3 * WAIT_S + STOP_S)
@pytest.mark.parametrize("how", ["key", "sigint"])
def test_console_script_in_a_pty(tmp_path, child_env, pty_pair, how):
    """The installed ``wrench_teleop_node`` in a terminal: keys, the printed wrench, and
    the terminal given back whether the user quits with a key or with Ctrl-C (SIGINT)."""
    master, slave = pty_pair
    before = termios.tcgetattr(slave)
    cmd = ros_args(
        node_command("wrench_teleop_node", "flrs_ros.wrench_teleop_node"), ["force_step:=0.25"]
    )
    proc = subprocess.Popen(
        cmd, stdin=slave, stdout=slave, stderr=slave, env=child_env, cwd=tmp_path
    )
    text: list = []
    try:
        assert _read_until(master, text, "x or Ctrl-C", START_S), "".join(text)
        os.write(master, b"ee")
        assert _read_until(master, text, "+0.500", WAIT_S), "".join(text)
        if how == "key":
            os.write(master, b"x")
            assert _read_until(master, text, "quit", WAIT_S), "".join(text)
        else:
            proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=STOP_S)
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=STOP_S)
    assert code == 0, "".join(text)
    assert termios.tcgetattr(slave) == before, "terminal not restored"

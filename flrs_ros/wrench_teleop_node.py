"""wrench_teleop_node: drive the solver by hand, from a keyboard or a joystick.

Publishes ``wrench`` (geometry_msgs/WrenchStamped; reliable, depth 10) at a fixed
``rate`` [Hz] (a late tick also publishes the periods it missed, at most
``MAX_CATCH_UP``), stamped with the node's clock (strictly increasing), with ``header.frame_id =
frame_id`` (empty: the solver's geometry frame).  Every value it puts into a message is a Python
float (with the Kilted wheels an int in a float64 field is serialized with the wrong bits).

``mode: keyboard`` (default) reads single keys from the terminal on stdin (no echo, no
Enter; restored on exit, however the node ends)::

    force  [N]     q/a  +x/-x    w/s  +y/-y    e/d  +z/-z
    torque [N m]   u/j  +x/-x    i/k  +y/-y    o/l  +z/-z
    +/-  step x step_factor, / step_factor     space or 0  zero     x or Ctrl-C  quit

Each key moves one axis by ``force_step`` [N] or ``torque_step`` [N m], clamped to
``max_force`` / ``max_torque`` per axis; the current wrench is printed after every key.
``x`` publishes a zero wrench before the node leaves.

``mode: joy`` subscribes to ``joy`` (sensor_msgs/Joy).  While button
``joy.deadman_button`` is held, wrench component ``i`` is ``joy.scales[i] *
axes[joy.axes[i]]`` (``joy.axes[i] = -1``: not mapped, 0), clamped to ``max_force`` /
``max_torque`` per axis as in keyboard mode.  Released, the wrench is
zero: that zero is published as soon as the Joy message that says so arrives, and the
fixed-rate stream goes on one period after it.  The wrench is also zero when no Joy
message came for ``joy.timeout`` s (a joystick unplugged, a driver stopped), and before
the first Joy message.
A Joy message it cannot use (a mapped axis NaN or infinite, no deadman button) also gives
zero, with a throttled warning; a mapped axis the message lacks counts as 0 (warned).  An
unexpected error in a callback is logged (throttled) and makes the wrench zero; the
stream goes on.

Bad parameters are refused with the reason: at start (the node exits with code 2) and at
run time (``ros2 param set`` gets the reason).
"""

from __future__ import annotations

import math
import os
import select
import sys
import time

from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.task import Future

from . import conversions as conv
from . import qos
from .node_base import NodeBase, Param, declare_parameters, defaults, guarded, plain, run

__all__ = [
    "WrenchTeleopNode",
    "KeyboardTeleop",
    "joy_wrench",
    "check_parameters",
    "main",
    "DEFAULTS",
    "KEYS",
    "EXIT_OK",
    "EXIT_SETUP",
]

EXIT_OK, EXIT_SETUP = 0, 2
#: Errors of the constructor that are bad parameters (exit EXIT_SETUP with the reason).
SETUP_ERRORS = (ValueError, ParameterException)

WRENCH_QOS = qos.reliable(10)
JOY_QOS = qos.reliable(10)
#: How often keyboard mode looks at stdin [s] (independent of ``rate``).
KEY_POLL_S = 0.02
#: Periods a late tick makes up, at most (see _on_tick): rcl skips the timer periods
#: that passed while the process was descheduled, and on a loaded 2-core machine that
#: cost 1.6 % of a 50 Hz stream over 30 s.  Longer stalls are not made up.
MAX_CATCH_UP = 4

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")
#: Seconds between two log lines about the same kind of trouble in a callback.
THROTTLE_S = 5.0

#: key -> (component index, sign): q/a, w/s, e/d move force x, y, z and u/j, i/k, o/l
#: torque x, y, z, the first key of each pair up (+1), the second down (-1).
KEYS = {key: (i // 2, -1.0 if i % 2 else +1.0) for i, key in enumerate("qawsedujikol")}
STEP_UP, STEP_DOWN = ("+", "="), ("-", "_")
ZERO = (" ", "0")
QUIT = ("x", "X", "\x04")  # x, or Ctrl-D

HELP = """\
wrench_teleop_node: keyboard mode, publishing WrenchStamped on '{topic}' at {rate:g} Hz
  force  [N]     q/a  +x/-x    w/s  +y/-y    e/d  +z/-z
  torque [N m]   u/j  +x/-x    i/k  +y/-y    o/l  +z/-z
  + / -          step x {factor:g} / {factor:g}
  space or 0     zero wrench
  x or Ctrl-C    quit"""

PARAMETERS = (
    Param(
        "mode",
        "keyboard",
        "keyboard (keys in this terminal) or joy (sensor_msgs/Joy on 'joy')",
        read_only=True,
        constraints="one of: keyboard, joy",
    ),
    Param("rate", 50.0, "WrenchStamped publish rate [Hz]", range=(0.1, 1000.0), read_only=True),
    Param(
        "frame_id",
        "",
        "header.frame_id of the wrench (empty: the solver's geometry frame)",
        read_only=True,
    ),
    Param(
        "force_step",
        0.1,
        "Keyboard: force change per key [N]",
        range=(0.0, 1.0e6),
        constraints="> 0",
    ),
    Param(
        "torque_step",
        0.01,
        "Keyboard: torque change per key [N m]",
        range=(0.0, 1.0e6),
        constraints="> 0",
    ),
    Param(
        "step_factor",
        2.0,
        "Keyboard: '+' multiplies both steps by this, '-' divides",
        range=(1.0, 100.0),
        constraints="> 1",
    ),
    Param(
        "max_force",
        10.0,
        "Limit of each force component [N]",
        range=(0.0, 1.0e6),
        constraints="> 0",
    ),
    Param(
        "max_torque",
        1.0,
        "Limit of each torque component [N m]",
        range=(0.0, 1.0e6),
        constraints="> 0",
    ),
    Param(
        "joy.axes",
        [1, 0, 4, -1, -1, 3],
        "Joy: axis index for fx, fy, fz, tx, ty, tz (-1: not mapped)",
        constraints="6 integers >= -1",
    ),
    Param(
        "joy.scales",
        [5.0, 5.0, 5.0, 0.5, 0.5, 0.5],
        "Joy: full deflection of each mapped axis, fx..tz [N, N m]",
        constraints="6 finite numbers",
    ),
    Param(
        "joy.deadman_button",
        4,
        "Joy: button that must be held for a non-zero wrench",
        range=(0, 255),
    ),
    Param(
        "joy.timeout",
        0.5,
        "Joy: zero wrench when no Joy message came for this long [s]",
        range=(0.001, 3600.0),
    ),
)
#: Built-in defaults by name (the table's).
DEFAULTS = defaults(PARAMETERS)


# --------------------------------------------------------------------------------------
# The logic, without ROS
# --------------------------------------------------------------------------------------


def check_parameters(p: dict) -> str | None:
    """The reason why the parameter values ``p`` are refused, or None if they are fine.

    Checks what a descriptor range cannot (strictly positive steps and limits, array
    lengths, finiteness); rclpy checks the ranges and types itself.
    """
    if p["mode"] not in ("keyboard", "joy"):
        return f"mode '{p['mode']}' is not one of keyboard, joy"
    for name in ("rate", "force_step", "torque_step", "max_force", "max_torque", "joy.timeout"):
        v = p[name]
        if not (math.isfinite(v) and v > 0.0):
            return f"{name} must be a finite number > 0, got {v!r}"
    if not (math.isfinite(p["step_factor"]) and p["step_factor"] > 1.0):
        return f"step_factor must be > 1, got {p['step_factor']!r}"
    axes, scales = list(p["joy.axes"]), list(p["joy.scales"])
    if len(axes) != 6 or any(int(a) < -1 for a in axes):
        return (
            f"joy.axes must be 6 axis indices (fx, fy, fz, tx, ty, tz; -1 = not mapped), "
            f"got {axes!r}"
        )
    if len(scales) != 6 or not all(math.isfinite(s) for s in scales):
        return f"joy.scales must be 6 finite numbers (fx..tz), got {scales!r}"
    if p["joy.deadman_button"] < 0:
        return f"joy.deadman_button must be >= 0, got {p['joy.deadman_button']!r}"
    return None


def joy_wrench(
    axes,
    buttons,
    mapping,
    scales,
    deadman: int,
    *,
    max_force: float = math.inf,
    max_torque: float = math.inf,
) -> tuple[list, str | None]:
    """Wrench (6 floats) from one Joy message's ``axes`` and ``buttons``.

    Zero unless ``buttons[deadman]`` is pressed.  A mapped axis that the message does not
    have counts as 0; a non-finite reading of a mapped axis (a driver gone wrong) makes the
    whole wrench zero, as a message that cannot be used.  Each force component is clamped to
    ``[-max_force, max_force]``, each torque component to ``max_torque`` (as in keyboard
    mode; this also bounds a product that overflows).  Returns ``(wrench, problem)`` where
    ``problem`` names a missing deadman button, the missing axes or the non-finite ones
    (for a throttled warning), else None.
    """
    zero = [0.0] * 6
    if deadman >= len(buttons):
        return zero, f"Joy has {len(buttons)} buttons, no deadman button {deadman}"
    if not buttons[deadman]:
        return zero, None
    out, missing, bad = [], [], []
    for index, scale in zip(mapping, scales):
        index = int(index)
        if index < 0:
            out.append(0.0)
        elif index >= len(axes):
            out.append(0.0)
            missing.append(str(index))
        else:
            value = float(axes[index])
            if not math.isfinite(value):
                bad.append(f"{index} ({value!r})")
                out.append(0.0)
                continue
            limit = max_force if len(out) < 3 else max_torque
            out.append(float(min(max(float(scale) * value, -limit), limit)))
    if bad:
        return zero, f"Joy axis {', '.join(bad)} is not finite: zero wrench"
    if missing:
        return out, f"Joy has {len(axes)} axes, no axis {', '.join(missing)}"
    return out, None


class KeyboardTeleop:
    """Keyboard state: the wrench, the steps and what each key does (no terminal I/O)."""

    def __init__(self, force_step, torque_step, step_factor, max_force, max_torque):
        self.wrench = [0.0] * 6
        self.force_step = float(force_step)
        self.torque_step = float(torque_step)
        self.step_factor = float(step_factor)
        self.max_force = float(max_force)
        self.max_torque = float(max_torque)
        self.quit = False

    def press(self, key: str) -> bool:
        """Apply one key; True if it was one of the keys (the state may have changed)."""
        k = key.lower() if key in KEYS or key.lower() in KEYS else key
        if k in KEYS:
            i, sign = KEYS[k]
            step, limit = (
                (self.force_step, self.max_force) if i < 3 else (self.torque_step, self.max_torque)
            )
            value = self.wrench[i] + sign * step
            value = min(max(value, -limit), limit)
            self.wrench[i] = 0.0 if abs(value) < 1e-9 * step else float(value)
        elif key in STEP_UP:
            self.force_step *= self.step_factor
            self.torque_step *= self.step_factor
        elif key in STEP_DOWN:
            self.force_step /= self.step_factor
            self.torque_step /= self.step_factor
        elif key in ZERO:
            self.wrench = [0.0] * 6
        elif key in QUIT:
            self.wrench = [0.0] * 6
            self.quit = True
        else:
            return False
        return True

    def line(self) -> str:
        """One line: the current wrench and steps."""
        f = " ".join(f"{v:+8.3f}" for v in self.wrench[:3])
        t = " ".join(f"{v:+8.4f}" for v in self.wrench[3:])
        return (
            f"force [N] {f}   torque [N m] {t}   "
            f"step {self.force_step:.4g} N, {self.torque_step:.4g} N m"
        )


class _Terminal:
    """stdin in cbreak mode (keys without Enter, no echo; Ctrl-C still a signal).

    ``restore`` puts the saved attributes back; it runs once, from ``close`` of the node,
    from ``atexit``, whichever comes first.
    """

    def __init__(self, fd: int):
        import atexit
        import termios
        import tty

        if not os.isatty(fd):
            raise ValueError(
                "keyboard mode needs a terminal on stdin (run it in a terminal, "
                "or use -p mode:=joy)"
            )
        self.fd = fd
        self._termios = termios
        self.saved = termios.tcgetattr(fd)
        tty.setcbreak(fd, termios.TCSANOW)
        self._restored = False
        atexit.register(self.restore)

    def read(self) -> str | None:
        """Keys typed so far ('' if none); None when stdin was closed."""
        ready, _, _ = select.select([self.fd], [], [], 0.0)
        if not ready:
            return ""
        data = os.read(self.fd, 256)
        if not data:
            return None
        return data.decode("utf-8", errors="replace")

    def restore(self) -> None:
        if self._restored:
            return
        self._restored = True
        try:
            self._termios.tcsetattr(self.fd, self._termios.TCSADRAIN, self.saved)
        except Exception:  # noqa: BLE001 -- the terminal may be gone already
            pass


# --------------------------------------------------------------------------------------
# Node
# --------------------------------------------------------------------------------------


class WrenchTeleopNode(NodeBase, Node):
    """Publishes the keyboard's or the joystick's wrench at ``rate``; ``finished`` is
    done when the user quits (keyboard)."""

    def __init__(
        self,
        node_name: str = "wrench_teleop_node",
        *,
        stdin_fd: int | None = None,
        stdout=None,
        **kwargs,
    ):
        super().__init__(node_name, **kwargs)
        p = declare_parameters(self, PARAMETERS, "wrench_teleop_node")
        reason = check_parameters(p)
        if reason is not None:
            raise ValueError(reason)
        self.p = p
        self.finished = Future()
        self.published = 0
        self.callback_errors = 0  # exceptions caught by guarded callbacks
        self._out = stdout if stdout is not None else sys.stdout
        self._wrench = [0.0] * 6
        self._pub = self.create_publisher(WrenchStamped, "wrench", WRENCH_QOS)
        self._terminal = None
        self._keyboard = None
        self._joy_sub = None
        self._last_joy = None  # monotonic time of the last Joy message
        self._silent = True
        self._held = False  # the deadman button, as of the last Joy message
        self._joy_warned = {}  # problem -> monotonic time of its last warning
        if p["mode"] == "keyboard":
            self._start_keyboard(p, sys.stdin.fileno() if stdin_fd is None else stdin_fd)
        else:
            from sensor_msgs.msg import Joy

            self._joy_sub = self.create_subscription(Joy, "joy", self._on_joy, JOY_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._period_ns = int(round(1e9 / p["rate"]))
        self._tick0_ns = time.monotonic_ns()
        self._ticks = 0
        self.ticks_made_up = 0
        self._last_stamp_ns = 0
        self._timer = self.create_timer(1.0 / p["rate"], self._on_tick)
        joy = ""
        if self._joy_sub is not None:
            joy = (
                f"; Joy on {self._joy_sub.topic_name}, deadman button "
                f"{p['joy.deadman_button']}, timeout {p['joy.timeout']:g} s"
            )
        self.get_logger().info(
            f"{p['mode']} mode: publishing {self._pub.topic_name} at {p['rate']:g} Hz, "
            f"frame '{p['frame_id']}'{joy}"
        )

    def _start_keyboard(self, p: dict, fd: int) -> None:
        """Keyboard mode: the key state, the terminal in cbreak mode, the help text and
        the timer that reads the keys."""
        self._keyboard = KeyboardTeleop(
            p["force_step"], p["torque_step"], p["step_factor"], p["max_force"], p["max_torque"]
        )
        self._terminal = _Terminal(fd)
        self._say(HELP.format(topic=self._pub.topic_name, rate=p["rate"], factor=p["step_factor"]))
        self._say(self._keyboard.line())
        self._key_timer = self.create_timer(KEY_POLL_S, self._on_keys)

    def _callback_failed(self, kind: str, exc: Exception) -> None:
        """A callback raised (see :func:`~flrs_ros.node_base.guarded`): count it, log it
        (throttled), and make the wrench zero until a callback succeeds again; the
        fixed-rate stream goes on."""
        self.callback_errors += 1
        self._wrench = [0.0] * 6
        if self._keyboard is not None:
            self._keyboard.wrench = [0.0] * 6
        self.get_logger().error(
            f"{kind} callback failed, publishing a zero wrench: {exc!r}",
            throttle_duration_sec=THROTTLE_S,
        )

    @property
    def wrench(self) -> list:
        """The wrench that the next tick publishes (fx, fy, fz, tx, ty, tz)."""
        return list(self._wrench)

    # parameters --------------------------------------------------------------------------

    def _on_set_parameters(self, params) -> SetParametersResult:
        values = dict(self.p)
        for param in params:
            if param.name in values:
                values[param.name] = plain(param.value)
        reason = check_parameters(values)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        self.p = values
        if self._keyboard is not None:
            kb = self._keyboard
            kb.force_step, kb.torque_step = values["force_step"], values["torque_step"]
            kb.step_factor = values["step_factor"]
            kb.max_force, kb.max_torque = values["max_force"], values["max_torque"]
        return SetParametersResult(successful=True)

    # keyboard ----------------------------------------------------------------------------

    def _say(self, text: str) -> None:
        print(text, file=self._out, flush=True)

    @guarded("keyboard")
    def _on_keys(self) -> None:
        keys = self._terminal.read()
        if keys is None:  # stdin closed: as if the user quit
            keys = "x"
        changed = False
        for key in keys:
            changed |= self._keyboard.press(key)
            if self._keyboard.quit:
                break
        self._wrench = list(self._keyboard.wrench)
        if changed:
            self._say(self._keyboard.line())
        if self._keyboard.quit:
            self._on_publish()  # the zero wrench, before leaving
            self._say("quit")
            self._key_timer.cancel()
            self._timer.cancel()
            if not self.finished.done():
                self.finished.set_result(EXIT_OK)

    # joystick ----------------------------------------------------------------------------

    @guarded("joy")
    def _on_joy(self, msg) -> None:
        self._last_joy = time.monotonic()
        wrench, problem = joy_wrench(
            msg.axes,
            msg.buttons,
            self.p["joy.axes"],
            self.p["joy.scales"],
            self.p["joy.deadman_button"],
            max_force=self.p["max_force"],
            max_torque=self.p["max_torque"],
        )
        if problem is not None:
            self._warn_joy(problem)
        if self._silent:
            self._silent = False
            self.get_logger().info("joystick heard")
        self._wrench = wrench
        deadman = self.p["joy.deadman_button"]
        held = deadman < len(msg.buttons) and bool(msg.buttons[deadman])
        if self._held and not held:
            # Released: the zero goes out now, not at the next tick, and the fixed-rate
            # stream goes on one period after it.
            self._on_publish()
            self._timer.reset()
            self._tick0_ns, self._ticks = time.monotonic_ns(), 0
        self._held = held

    def _warn_joy(self, problem: str) -> None:
        """A warning per kind of problem, at most every THROTTLE_S (rclpy's throttle is
        per call site: one problem would hide the next)."""
        now = time.monotonic()
        if now - self._joy_warned.get(problem, -math.inf) < THROTTLE_S:
            return
        if len(self._joy_warned) > 64:
            self._joy_warned.clear()
        self._joy_warned[problem] = now
        self.get_logger().warning(f"{problem}: check the joy.* parameters and the joystick driver")

    def _check_silence(self) -> None:
        if self._last_joy is None or self._silent:
            self._wrench = [0.0] * 6
            return
        if time.monotonic() - self._last_joy > self.p["joy.timeout"]:
            self._wrench = [0.0] * 6
            self._silent = True
            self._held = False
            self.get_logger().warning(
                f"no Joy message for {self.p['joy.timeout']:g} s: zero wrench until the "
                "joystick is heard again"
            )

    # publishing --------------------------------------------------------------------------

    @guarded("publish timer")
    def _on_tick(self) -> None:
        """One message per period, and the periods a late tick missed (at most
        MAX_CATCH_UP more), so that the stream keeps its rate on a busy machine."""
        due = (time.monotonic_ns() - self._tick0_ns) // self._period_ns
        behind = due - self._ticks
        if behind > MAX_CATCH_UP + 1:
            self._ticks = due - (MAX_CATCH_UP + 1)
            behind = MAX_CATCH_UP + 1
        for _ in range(max(behind, 1)):
            self._on_publish()
        self.ticks_made_up += max(behind - 1, 0)
        self._ticks += max(behind, 1)

    def _on_publish(self) -> None:
        if self._joy_sub is not None:
            self._check_silence()
        msg = WrenchStamped()
        # Strictly increasing stamps, also for the messages of one catch-up.
        ns = max(self.get_clock().now().nanoseconds, self._last_stamp_ns + 1)
        self._last_stamp_ns = ns
        conv.set_time(msg.header.stamp, ns)
        msg.header.frame_id = self.p["frame_id"]
        w = [float(v) for v in self._wrench]
        f, t = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, t.x, t.y, t.z = w
        self._pub.publish(msg)
        self.published += 1

    def close(self) -> None:
        """Give the terminal back (keyboard mode); safe to call more than once."""
        if self._terminal is not None:
            self._terminal.restore()

    def destroy_node(self):
        self.close()
        return super().destroy_node()


def main(args=None) -> int:
    """Console entry point ``wrench_teleop_node [--ros-args -p mode:=joy ...]``: exit 0
    when the user quits or the process is stopped, 2 with the reason for bad parameters
    (see :func:`flrs_ros.node_base.run`)."""
    return run("wrench_teleop_node", WrenchTeleopNode, args, SETUP_ERRORS, EXIT_SETUP)


if __name__ == "__main__":
    raise SystemExit(main())

"""Teleop floors on loopback: run ``python benchmarks/bench_teleop.py``.

Starts ``wrench_teleop_node`` in joystick mode as a child process and, from this
process, plays the joystick driver (sensor_msgs/Joy) and the solver (a WrenchStamped
subscriber):

1. Rate: ``--duration`` s (30) of the wrench stream at ``--rate`` Hz (50); the rate from
   the messages received in that window and from the teleop's own stamps, and the
   longest gap between two stamps.  Floor: within 1 % of ``--rate``.
2. Deadman: ``--releases`` times (20), the deadman held (Joy at 20 Hz, as joy_node's
   autorepeat) until the held wrench arrives, then released; the time from sending the
   release to the first zero wrench, by its stamp (the teleop published it) and by its
   arrival here.  Floor: the zero is published within one period (1 / rate) every time.

The machine is shared: a floor missed here prints ``NOT met`` and the script exits 0
(``--strict``: exit 1).  Discovery stays on this machine (LOCALHOST, random
ROS_DOMAIN_ID); the child is stopped by its PID with SIGINT.
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from pathlib import Path

# node_procs: the process helpers the node tests use too.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "ros"))
from node_procs import ChildProcess, child_env, keep_dds_on_loopback, node_command, ros_args

keep_dds_on_loopback("flrs-bench-teleop-logs-")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from flrs_core.studies.common import cpu_model  # noqa: E402

#: The floors of issue #16.
RATE_ERROR = 0.01  # published rate within 1 % over the window
DEADMAN_PERIODS = 1.0  # zero wrench within one period of the release
JOY_PERIOD_S = 0.05  # a joystick driver's autorepeat (joy_node: 20 Hz)
START_S = 90.0  # child start and discovery: a deadline for hangs


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Peer:
    """Joy publisher and WrenchStamped recorder in this process."""

    def __init__(self):
        import rclpy
        from geometry_msgs.msg import WrenchStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from sensor_msgs.msg import Joy

        from flrs_ros import qos

        self._rclpy = rclpy
        self._Joy = Joy
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("bench_teleop_peer", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.joy_pub = self.node.create_publisher(Joy, "joy", qos.reliable(10))
        self.received = []  # (arrival monotonic [s], stamp [ns], is zero)
        self.node.create_subscription(WrenchStamped, "wrench", self._on_wrench, qos.reliable(1000))

    def _on_wrench(self, msg) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        zero = not any((f.x, f.y, f.z, t.x, t.y, t.z))
        self.received.append((time.monotonic(), _ns(msg.header.stamp), zero))

    def joy(self, held: bool) -> tuple:
        """Publish one Joy (deadman button 0; axis 0 deflected); (monotonic, clock ns)."""
        msg = self._Joy()
        msg.axes = [0.5, 0.0, 0.0, 0.0]
        msg.buttons = [1 if held else 0]
        ns = self.node.get_clock().now().nanoseconds
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        t = time.monotonic()
        self.joy_pub.publish(msg)
        return t, ns

    def spin_for(self, seconds: float, until=None) -> bool:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if until is not None and until():
                return True
            self.executor.spin_once(timeout_sec=0.002)
        return until is not None and bool(until())

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def bench_rate(peer: Peer, duration: float) -> dict:
    start = len(peer.received)
    t0 = time.monotonic()
    peer.spin_for(duration)
    t1 = time.monotonic()
    window = [r for r in peer.received[start:] if t0 <= r[0] < t1]
    stamps = np.array([r[1] for r in window], dtype=np.int64)
    gaps = np.diff(stamps) / 1e9 if stamps.size > 1 else np.array([np.nan])
    return {
        "received": len(window),
        "window_s": t1 - t0,
        "rate_received_hz": len(window) / (t1 - t0),
        "rate_stamps_hz": (stamps.size - 1) / ((stamps[-1] - stamps[0]) / 1e9)
        if stamps.size > 1
        else float("nan"),
        "longest_gap_ms": float(np.max(gaps)) * 1e3,
    }


def bench_deadman(peer: Peer, releases: int, period: float) -> dict:
    published_ms, arrived_ms, missing = [], [], 0
    for _ in range(releases):
        # Held (20 Hz Joy) until a held, non-zero wrench arrives that the teleop made after
        # the deadman was pressed.
        pressed_ns = peer.joy(True)[1]
        next_joy = time.monotonic() + JOY_PERIOD_S

        def held_seen():
            return any(not z and s > pressed_ns for _, s, z in peer.received[-5:])

        deadline = time.monotonic() + 10.0
        while not held_seen() and time.monotonic() < deadline:
            if time.monotonic() >= next_joy:
                peer.joy(True)
                next_joy += JOY_PERIOD_S
            peer.executor.spin_once(timeout_sec=0.002)
        # A little more of the held stream, so that the release lands at a random phase
        # of the teleop's timer.
        hold_until = time.monotonic() + 0.1 + 0.1 * np.random.random()
        while time.monotonic() < hold_until:
            if time.monotonic() >= next_joy:
                peer.joy(True)
                next_joy += JOY_PERIOD_S
            peer.executor.spin_once(timeout_sec=0.002)
        start = len(peer.received)
        t_rel, ns_rel = peer.joy(False)

        def zero_after():
            return next((r for r in peer.received[start:] if r[2] and r[1] > ns_rel), None)

        if not peer.spin_for(10.0, lambda: zero_after() is not None):
            missing += 1
            continue
        arrival, stamp, _ = zero_after()
        published_ms.append((stamp - ns_rel) / 1e6)
        arrived_ms.append((arrival - t_rel) * 1e3)
        peer.spin_for(0.1)  # released for a while, as a hand would
    pub = np.array(published_ms) if published_ms else np.array([np.nan])
    arr = np.array(arrived_ms) if arrived_ms else np.array([np.nan])
    return {
        "releases": releases,
        "missing": missing,
        "published_p50_ms": float(np.median(pub)),
        "published_max_ms": float(np.max(pub)),
        "arrived_p50_ms": float(np.median(arr)),
        "arrived_max_ms": float(np.max(arr)),
        "within_period": int(np.sum(pub <= DEADMAN_PERIODS * period * 1e3)),
        "period_ms": period * 1e3,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="rate window [s]")
    ap.add_argument("--rate", type=float, default=50.0, help="teleop rate [Hz]")
    ap.add_argument("--releases", type=int, default=20, help="deadman releases")
    ap.add_argument("--strict", action="store_true", help="exit 1 when a floor is missed")
    opts = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="flrs-bench-teleop-"))
    import os

    print(
        f"machine: {cpu_model()}; ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} out={tmp}", flush=True
    )
    cmd = ros_args(
        node_command("wrench_teleop_node", "flrs_ros.wrench_teleop_node"),
        [
            "mode:=joy",
            f"rate:={opts.rate!r}",
            "joy.deadman_button:=0",
            "joy.axes:=[0, -1, -1, -1, -1, -1]",
            "joy.timeout:=5.0",
        ],
    )
    child = ChildProcess(cmd, child_env(), tmp / "teleop.log", cwd=tmp)
    peer = None
    try:
        if not child.wait_for("joy mode: publishing", START_S):
            print(f"wrench_teleop_node did not start:\n{child.text()}")
            return 1
        peer = Peer()
        if not peer.spin_for(
            START_S, lambda: len(peer.received) >= 5 and peer.joy_pub.get_subscription_count() > 0
        ):
            print("no wrench stream from wrench_teleop_node (discovery)")
            return 1
        rate = bench_rate(peer, opts.duration)
        print("rate:", ", ".join(f"{k} {v:.4g}" for k, v in rate.items()), flush=True)
        dead = bench_deadman(peer, opts.releases, 1.0 / opts.rate)
        print("deadman:", ", ".join(f"{k} {v:.4g}" for k, v in dead.items()), flush=True)
    finally:
        if peer is not None:
            peer.close()
        code = child.stop(signal.SIGINT)
    print(f"teleop exit code after SIGINT: {'hung' if code is None else code}")

    err_rx = abs(rate["rate_received_hz"] - opts.rate) / opts.rate
    err_st = abs(rate["rate_stamps_hz"] - opts.rate) / opts.rate
    floors = [
        (
            f"rate received over {rate['window_s']:.0f} s within 1 % of {opts.rate:g} Hz",
            f"{rate['rate_received_hz']:.3f} Hz ({100 * err_rx:.2f} %)",
            err_rx <= RATE_ERROR,
        ),
        (
            f"rate by stamps within 1 % of {opts.rate:g} Hz",
            f"{rate['rate_stamps_hz']:.3f} Hz ({100 * err_st:.2f} %)",
            err_st <= RATE_ERROR,
        ),
        (
            f"deadman release -> zero published within one period ({dead['period_ms']:g} ms)",
            f"{dead['within_period']} of {dead['releases']}; p50 {dead['published_p50_ms']:.2f} "
            f"ms, max {dead['published_max_ms']:.2f} ms (arrived: p50 "
            f"{dead['arrived_p50_ms']:.2f}, max {dead['arrived_max_ms']:.2f} ms)",
            dead["within_period"] == dead["releases"],
        ),
    ]
    print(f"\nwrench_teleop_node ({cpu_model()}):")
    missed = False
    for name, value, ok in floors:
        print(f"floor {name}: {'met' if ok else 'NOT met'}  [{value}]")
        missed |= not ok
    return 1 if (missed and opts.strict) else 0


if __name__ == "__main__":
    raise SystemExit(main())

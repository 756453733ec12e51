"""Lifecycle timing of solver_node: run ``python benchmarks/bench_lifecycle.py``.

A solver_node process started with ``autostart:=false`` (kernels loaded from the warm
on-disk cache before rclpy starts, as every start does) is driven from this process
through its standard lifecycle services, ``--cycles`` times:

    configure -> activate -> (one command answered) -> deactivate -> cleanup

and reports, per cycle, configure-to-active (configure request sent until the activate
response is back) and activate-to-first-answer (activate response until the answer to a
command sent once the new endpoints have matched).  The issue's floor:
configure-to-active <= 2 s on a warm cache.  What configure does: check the parameters,
build the default geometry and the solver options, ``flrs_core.warmup()`` and a warm-up
solve per method, create the endpoints.  The process's ``main()`` has loaded the kernels
from the cache before rclpy started (so a signal can stop a compile at once); that load
is in the autostart figure, not in configure's.
It also reports the start of a process with autostart (launch until "ready:"), for
context.  A floor missed on a busy machine prints ``NOT met`` and exits 0 (``--strict``:
exit 1).  Discovery stays on this machine; the child is stopped by its PID.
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

keep_dds_on_loopback("flrs-bench-logs-")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

FLOOR_CONFIGURE_TO_ACTIVE_S = 2.0
START_S = 120.0  # a start that loads the kernels on a busy machine, with room
WAIT_S = 60.0


def _solver(params, log) -> ChildProcess:
    return ChildProcess(
        ros_args(node_command("solver_node", "flrs_ros.solver_node"), params),
        child_env(),
        log,
        cwd=REPO,
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=5)
    ap.add_argument("--strict", action="store_true", help="exit 1 when a floor is missed")
    args = ap.parse_args(argv)

    import rclpy
    from flrs_interfaces.msg import ContactForces
    from geometry_msgs.msg import WrenchStamped
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from flrs_core.studies.common import cpu_model
    from flrs_ros import qos

    tmp = Path(tempfile.mkdtemp(prefix="flrs-bench-lifecycle-"))
    rclpy.init()
    node = Node("lifecycle_bench")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    change = node.create_client(ChangeState, "/solver_node/change_state")
    get = node.create_client(GetState, "/solver_node/get_state")
    wrench_pub = node.create_publisher(WrenchStamped, "/wrench", qos.reliable(10))
    answers = {}
    node.create_subscription(
        ContactForces,
        "/contact_forces",
        lambda m: answers.setdefault(m.command_stamp.sec * 10**9 + m.command_stamp.nanosec, m),
        qos.reliable(100),
    )

    def spin_until(predicate, timeout=WAIT_S) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            executor.spin_once(timeout_sec=0.005)
        return bool(predicate())

    def call(client, request):
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=WAIT_S)
        if not future.done():
            raise RuntimeError(f"{client.srv_name} did not answer")
        return future.result()

    def transition(tid) -> bool:
        req = ChangeState.Request()
        req.transition.id = tid
        return call(change, req).success

    def send() -> int:
        msg = WrenchStamped()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.wrench.force.x = 1.0
        wrench_pub.publish(msg)
        return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec

    configure_to_active, first_answer = [], []
    child = _solver(["autostart:=false", "command_timeout:=0.0"], tmp / "managed.log")
    code = 0
    try:
        if not child.wait_for("unconfigured", START_S):
            raise RuntimeError(f"solver_node did not start:\n{child.text()}")
        if not spin_until(lambda: change.service_is_ready() and get.service_is_ready()):
            raise RuntimeError("lifecycle services not discovered")
        state = call(get, GetState.Request()).current_state.label
        for _ in range(args.cycles):
            t0 = time.perf_counter()
            ok = transition(Transition.TRANSITION_CONFIGURE)
            ok = ok and transition(Transition.TRANSITION_ACTIVATE)
            t1 = time.perf_counter()
            if not ok:
                raise RuntimeError(f"configure/activate refused:\n{child.text()[-2000:]}")
            configure_to_active.append(t1 - t0)
            # The first command after activation, once the endpoints have matched.
            if not spin_until(lambda: wrench_pub.get_subscription_count() > 0):
                raise RuntimeError("wrench subscription not matched")
            t2 = time.perf_counter()
            ns = send()
            if not spin_until(lambda: ns in answers):
                raise RuntimeError("no answer after activation")
            first_answer.append(time.perf_counter() - t2)
            if not answers[ns].converged:
                raise RuntimeError(f"answer not converged: {answers[ns]}")
            transition(Transition.TRANSITION_DEACTIVATE)
            transition(Transition.TRANSITION_CLEANUP)
            # Cleanup destroys the endpoints: wait until the graph shows it, so that the
            # next cycle's match is a new one.
            spin_until(lambda: wrench_pub.get_subscription_count() == 0)
        child.stop(signal.SIGINT)

        t0 = time.perf_counter()
        auto = _solver([], tmp / "autostart.log")
        started = auto.wait_for("ready:", START_S)
        autostart_s = time.perf_counter() - t0
        auto.stop(signal.SIGINT)
        if not started:
            raise RuntimeError(f"autostart solver_node did not start:\n{auto.text()}")
    finally:
        child.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()

    c2a = np.array(configure_to_active)
    fa = np.array(first_answer) * 1e3
    print(
        f"solver_node lifecycle over its services, {args.cycles} cycles; state at start: "
        f"{state}; {cpu_model()}, shared machine"
    )
    print("cycle | configure-to-active s | activate-to-first-answer ms")
    for i, (a, b) in enumerate(zip(c2a, fa), 1):
        print(f"{i:5} | {a:21.3f} | {b:27.1f}")
    print(
        f"median configure-to-active: {np.median(c2a):.3f} s (max {c2a.max():.3f} s); "
        f"first answer median {np.median(fa):.1f} ms (sent once the new endpoints "
        "matched)"
    )
    print(f"process start with autostart until 'ready:': {autostart_s:.2f} s")
    met = float(c2a.max()) <= FLOOR_CONFIGURE_TO_ACTIVE_S
    print(
        f"floor configure-to-active <= {FLOOR_CONFIGURE_TO_ACTIVE_S:g} s (every cycle): "
        f"{'met' if met else 'NOT met'}"
    )
    if args.strict and not met:
        code = 1
    return code


if __name__ == "__main__":
    raise SystemExit(main())

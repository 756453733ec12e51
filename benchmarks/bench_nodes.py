"""Bounded node benchmarks on loopback: run ``python benchmarks/bench_nodes.py``.

1. Across processes, ``--runs`` times: load_generator_node -> solver_node at 1 kHz for
   ``--duration`` s with answer_every_command (answered share, end-to-end latency
   p50/p99, CPU of both processes, solver RSS), and in the same run the same load
   generator against a bare rclpy echo node (``--echo-node``: takes the wrench, publishes
   an empty ContactForces with its stamp) as the peer baseline for per-message overhead.
2. Across processes, timer mode with publish_rate 1000 Hz: the contact_forces output
   rate seen by a third process (this one) while commands arrive at 1 kHz, and the load
   generator's answered / superseded / lost counts.
3. In one process: ``solve`` service round trip (SingleThreadedExecutor spin, and the
   experimental EventsExecutor for comparison).

Medians over the runs are compared with the floors of the performance issue.  The
machine is shared: read a run against its echo peer, not against an absolute number.
Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, random
ROS_DOMAIN_ID); children are stopped by PID with SIGINT (then SIGTERM).
"""

from __future__ import annotations

import argparse
import csv
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# node_procs: the process helpers the node tests use too.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "ros"))
from node_procs import (
    ChildProcess,
    child_env,
    cpu_seconds,
    keep_dds_on_loopback,
    memory_mb,
    node_command,
    ros_args,
)

keep_dds_on_loopback("flrs-bench-logs-")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

#: The floors of the performance issue.
FLOORS = {
    "answered_share": 1.0,  # every command answered
    "latency_p50_ms": 1.0,
    "latency_p99_ms": 5.0,
    "timer_rate_error": 0.01,  # output rate within 1 % of 1 kHz
    "service_p50_ms": 0.5,
}

SOLVER_EVERY = ["answer_every_command:=true", "command_timeout:=0.0"]


from flrs_core.studies.common import cpu_model  # noqa: E402  (one definition)


def _start(args, log, needle="ready") -> ChildProcess:
    child = ChildProcess(args, child_env(), log, cwd=Path.cwd())
    if not child.wait_for(needle, 60.0):
        child.close()
        raise RuntimeError(f"{args[0]} did not start:\n{child.text()}")
    return child


def _start_solver(params, log) -> ChildProcess:
    return _start(ros_args(node_command("solver_node", "flrs_ros.solver_node"), params), log)


def _start_echo(log) -> ChildProcess:
    return _start([sys.executable, str(Path(__file__).resolve()), "--echo-node"], log)


def _stop(child: ChildProcess):
    """SIGINT by its PID; the exit code, or "hung" (then terminated)."""
    code = child.stop(signal.SIGINT)
    return "hung" if code is None else code


def _load(params, out):
    args = ros_args(
        node_command("load_generator_node", "flrs_ros.load_generator_node"),
        params + [f"output:={out}"],
    )
    return subprocess.Popen(
        args, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _drive(server, duration, rate, out, extra=()):
    """Run the load generator against ``server`` (a ChildProcess); sample CPU and RSS."""
    load = _load(
        [
            f"rate:={rate}",
            f"duration:={duration}",
            "sequence:=random",
            "count:=100000",
            "answer_timeout:=3.0",
            *extra,
        ],
        out,
    )
    # CPU over the middle of the run (after discovery, before the drain).
    t_start = time.monotonic()
    samples = []
    while load.poll() is None:
        now = time.monotonic()
        try:
            samples.append(
                (now, cpu_seconds(server.pid), cpu_seconds(load.pid), memory_mb(server.pid))
            )
        except (OSError, IndexError):
            pass
        time.sleep(0.5)
        if now - t_start > duration + 90:  # overdue: stop it by its PID
            load.send_signal(signal.SIGINT)
            try:
                load.wait(timeout=15)
            except subprocess.TimeoutExpired:
                load.kill()
    text = load.stdout.read()
    mid = [s for s in samples if t_start + 3.0 <= s[0] <= t_start + duration]
    if len(mid) >= 2:
        dt = mid[-1][0] - mid[0][0]
        server_cpu = 100.0 * (mid[-1][1] - mid[0][1]) / dt
        load_cpu = 100.0 * (mid[-1][2] - mid[0][2]) / dt
    else:
        server_cpu = load_cpu = float("nan")
    rss = max((s[3].get("VmRSS", 0.0) for s in samples), default=float("nan"))
    anon = max((s[3].get("RssAnon", 0.0) for s in samples), default=float("nan"))
    return text, server_cpu, load_cpu, rss, anon


def _latency_figures(rows, duration):
    lat = np.array([float(r["latency_s"]) for r in rows if r["outcome"] == "answered"]) * 1e3
    sent = len(rows)
    return {
        "sent": sent,
        "answered": int(lat.size),
        "answered_share": lat.size / sent if sent else 0.0,
        "lost": sum(r["outcome"] == "lost" for r in rows),
        "send_rate_hz": sent / duration,
        "latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else float("nan"),
        "latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else float("nan"),
        "latency_max_ms": float(lat.max()) if lat.size else float("nan"),
    }


def _measure(proc, role, duration, rate, out):
    """Drive ``proc`` (``role``: "solver" or "echo") with the load generator, its rows
    into ``out``, then stop it.  Returns ``(figures, summary)``: the latency figures
    with the CPU shares [%] of the process and the load generator, the process's peak
    RSS and anonymous RSS [MB] and its exit code; the load generator's printed summary."""
    try:
        text, cpu, load_cpu, rss, anon = _drive(proc, duration, rate, out)
    finally:
        code = _stop(proc)
    r = _latency_figures(_rows(out), duration)
    r[f"{role}_cpu_pct"], r["load_cpu_pct"] = cpu, load_cpu
    r[f"{role}_rss_mb"], r[f"{role}_rss_anon_mb"], r[f"{role}_exit"] = rss, anon, code
    return r, text


def bench_answer_every(duration, rate, tmp, tag):
    proc = _start_solver(SOLVER_EVERY, tmp / f"solver-{tag}.log")
    return _measure(proc, "solver", duration, rate, tmp / f"every-{tag}.csv")


def bench_echo(duration, rate, tmp, tag):
    proc = _start_echo(tmp / f"echo-{tag}.log")
    return _measure(proc, "echo", duration, rate, tmp / f"echo-{tag}.csv")


def bench_timer_output(duration, tmp, tag):
    import rclpy
    from flrs_interfaces.msg import ContactForces
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    proc = _start_solver(
        ["publish_rate:=1000.0", "command_timeout:=0.0"], tmp / f"solver-timer-{tag}.log"
    )
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_counter", context=ctx)
    times = []
    node.create_subscription(
        ContactForces,
        "contact_forces",
        lambda m: times.append(time.perf_counter()),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
    )
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        deadline = time.monotonic() + 30
        while node.count_publishers("contact_forces") == 0 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        load = _load(
            [
                "rate:=1000.0",
                f"duration:={duration}",
                "sequence:=random",
                "count:=100000",
                "answer_timeout:=1.0",
            ],
            tmp / f"timer-{tag}.csv",
        )
        while load.poll() is None:
            ex.spin_once(timeout_sec=0.01)
        load.stdout.read()
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        code = _stop(proc)
    t = np.array(times)
    # Steady state: the middle of the command run.
    lo, hi = t[0] + 0.25 * (t[-1] - t[0]), t[0] + 0.75 * (t[-1] - t[0])
    mid = t[(t >= lo) & (t <= hi)]
    rows = _rows(tmp / f"timer-{tag}.csv")
    answered = sum(r["outcome"] == "answered" for r in rows)
    return {
        "output_rate_hz": float((mid.size - 1) / (mid[-1] - mid[0])) if mid.size > 1 else 0.0,
        "commands": len(rows),
        "answered_share": answered / len(rows),
        "superseded": sum(r["outcome"] == "superseded" for r in rows),
        "lost": sum(r["outcome"] == "lost" for r in rows),
        "solver_exit": code,
    }


def bench_service(n):
    import rclpy
    from flrs_interfaces.srv import SolveGrasp
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    from flrs_ros.conversions import array_to_wrench
    from flrs_ros.solver_node import SolverNode

    saved = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    results = {}
    try:
        for name, make in (("single", SingleThreadedExecutor), ("events", EventsExecutor)):
            ctx = Context()
            rclpy.init(context=ctx)
            solver = SolverNode(context=ctx)
            client_node = rclpy.create_node("bench_client", context=ctx)
            client = client_node.create_client(SolveGrasp, "solve")
            ex = make(context=ctx)
            ex.add_node(solver)
            ex.add_node(client_node)
            try:
                deadline = time.monotonic() + 10
                while not client.service_is_ready() and time.monotonic() < deadline:
                    ex.spin_once(timeout_sec=0.05)
                req = SolveGrasp.Request()
                qs = np.random.default_rng(0).uniform(-1, 1, (n, 6))
                dts = []
                for q in qs:
                    req.wrench = array_to_wrench(q)
                    t0 = time.perf_counter()
                    fut = client.call_async(req)
                    ex.spin_until_future_complete(fut, timeout_sec=5.0)
                    dts.append(time.perf_counter() - t0)
                    if not fut.done() or not fut.result().success:
                        raise RuntimeError(f"service call failed ({name})")
                d = np.array(dts[n // 10 :]) * 1e3
                results[name] = {
                    "p50_ms": float(np.percentile(d, 50)),
                    "p99_ms": float(np.percentile(d, 99)),
                }
            finally:
                ex.shutdown()
                client_node.destroy_node()
                solver.destroy_node()
                rclpy.try_shutdown(context=ctx)
    finally:
        if saved is not None:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = saved
    return results


def echo_node() -> int:
    """The peer baseline: bare rclpy, no solver, the same QoS as solver_node."""
    import rclpy
    from flrs_interfaces.msg import ContactForces
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    # The QoS of solver_node (reliable, 100 deep), without importing flrs_core.
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    rclpy.init()
    node = rclpy.create_node("echo_node")
    pub = node.create_publisher(ContactForces, "contact_forces", qos)
    out = ContactForces(status=ContactForces.STATUS_CONVERGED, converged=True)

    def on_wrench(msg):
        out.command_stamp = msg.header.stamp
        pub.publish(out)

    node.create_subscription(WrenchStamped, "wrench", on_wrench, qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print("ready", flush=True)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _median(runs, key):
    vals = [r[key] for r in runs if isinstance(r.get(key), (int, float))]
    return float(np.median(vals)) if vals else float("nan")


def _fmt(d):
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in d.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="1 kHz run length [s]")
    ap.add_argument("--timer-duration", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--runs", type=int, default=3, help="repetitions of 1. and 2.")
    ap.add_argument("--service-calls", type=int, default=3000)
    ap.add_argument("--skip", nargs="*", default=(), choices=("every", "echo", "timer", "service"))
    ap.add_argument("--echo-node", action="store_true", help=argparse.SUPPRESS)
    opts = ap.parse_args(argv)
    if opts.echo_node:
        return echo_node()
    tmp = Path(tempfile.mkdtemp(prefix="flrs-bench-"))
    print(f"machine: {cpu_model()}; ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} out={tmp}")
    every, echo, timer = [], [], []
    for run in range(opts.runs):
        if "every" not in opts.skip:
            r, summary = bench_answer_every(opts.duration, opts.rate, tmp, run)
            if run == 0:
                print(summary)
            every.append(r)
            print(f"run {run} answer_every_command:", _fmt(r), flush=True)
        if "echo" not in opts.skip:
            r, _ = bench_echo(opts.duration, opts.rate, tmp, run)
            echo.append(r)
            print(f"run {run} echo peer:", _fmt(r), flush=True)
        if "timer" not in opts.skip:
            r = bench_timer_output(opts.timer_duration, tmp, run)
            timer.append(r)
            print(f"run {run} timer mode, publish_rate 1000:", _fmt(r), flush=True)
    service = None
    if "service" not in opts.skip:
        service = bench_service(opts.service_calls)
        print("in-process service round trip:", service)

    print(f"\nmedians of {opts.runs} runs ({cpu_model()}):")
    rows = []
    if every:
        share = _median(every, "answered_share")
        p50, p99 = _median(every, "latency_p50_ms"), _median(every, "latency_p99_ms")
        rows += [
            (
                "answered share (every command)",
                f"{share:.4f} (min {min(r['answered_share'] for r in every):.4f})",
                min(r["answered_share"] for r in every) >= FLOORS["answered_share"],
            ),
            ("latency p50 [ms]", f"{p50:.3f}", p50 <= FLOORS["latency_p50_ms"]),
            ("latency p99 [ms]", f"{p99:.3f}", p99 <= FLOORS["latency_p99_ms"]),
            ("solver CPU [% of a core]", f"{_median(every, 'solver_cpu_pct'):.1f}", None),
            ("load generator CPU [%]", f"{_median(every, 'load_cpu_pct'):.1f}", None),
            (
                "solver RSS [MB]",
                f"{_median(every, 'solver_rss_mb'):.0f} (anon "
                f"{_median(every, 'solver_rss_anon_mb'):.0f})",
                None,
            ),
        ]
    if echo:
        rows += [
            (
                "echo peer latency p50/p99 [ms]",
                f"{_median(echo, 'latency_p50_ms'):.3f} / {_median(echo, 'latency_p99_ms'):.3f}",
                None,
            ),
            ("echo peer CPU [%]", f"{_median(echo, 'echo_cpu_pct'):.1f}", None),
        ]
    if timer:
        rate = _median(timer, "output_rate_hz")
        rows += [
            (
                "timer output rate [Hz]",
                f"{rate:.1f}",
                abs(rate - 1000.0) <= FLOORS["timer_rate_error"] * 1000.0,
            ),
            (
                "timer mode lost / superseded",
                f"{_median(timer, 'lost'):.0f} / {_median(timer, 'superseded'):.0f}",
                _median(timer, "lost") == 0,
            ),
        ]
    if service:
        p50 = service["single"]["p50_ms"]
        rows.append(("service round trip p50 [ms]", f"{p50:.3f}", p50 <= FLOORS["service_p50_ms"]))
    width = max((len(r[0]) for r in rows), default=10)
    for name, value, ok in rows:
        verdict = "" if ok is None else ("floor met" if ok else "FLOOR NOT MET")
        print(f"  {name:<{width}}  {value:<24} {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

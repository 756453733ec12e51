"""Bounded node benchmarks on loopback: run ``python benchmarks/bench_nodes.py``.

1. Across processes: load_generator_node -> solver_node at 1 kHz for ``--duration`` s
   with answer_every_command (answered share, end-to-end latency p50/p99), and the
   solver's RSS.
2. Across processes, timer mode with publish_rate 1000 Hz: the contact_forces output
   rate seen by a third process (this one) while commands arrive at 1 kHz.
3. In one process: ``solve`` service round trip (SingleThreadedExecutor and
   EventsExecutor).

Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, random
ROS_DOMAIN_ID); children are stopped by PID with SIGINT (then SIGTERM).
"""

from __future__ import annotations

import argparse
import csv
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(1, 100)))
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="flrs-bench-logs-"))

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in
                                        env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _cmd(script, module):
    exe = Path(sys.executable).parent / script
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", module]


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _start_solver(params, log):
    args = _cmd("solver_node", "flrs_ros.solver_node") + ["--ros-args"]
    for p in params:
        args += ["-p", p]
    fh = open(log, "w")
    proc = subprocess.Popen(args, env=_env(), stdout=fh, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60
    while "ready" not in Path(log).read_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"solver did not start:\n{Path(log).read_text()}")
        time.sleep(0.05)
    return proc, fh


def _stop(proc, fh):
    proc.send_signal(signal.SIGINT)
    try:
        code = proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            code = proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
    fh.close()
    return code


def _load(params, out, timeout):
    args = _cmd("load_generator_node", "flrs_ros.load_generator_node") + ["--ros-args"]
    for p in params + [f"output:={out}"]:
        args += ["-p", p]
    return subprocess.Popen(args, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def bench_answer_every(duration, rate, tmp):
    proc, fh = _start_solver(["answer_every_command:=true", "command_timeout:=0.0",
                              "command_queue_depth:=100"], tmp / "solver1.log")
    rss = []
    try:
        out = tmp / "every.csv"
        load = _load([f"rate:={rate}", f"duration:={duration}", "sequence:=random",
                      "count:=100000", "answer_timeout:=3.0"], out, duration + 60)
        while load.poll() is None:
            rss.append(_rss_mb(proc.pid))
            time.sleep(0.5)
        text = load.stdout.read()
    finally:
        code = _stop(proc, fh)
    rows = _rows(out)
    lat = np.array([float(r["latency_s"]) for r in rows if r["outcome"] == "answered"]) * 1e3
    sent = len(rows)
    return {
        "sent": sent, "answered": lat.size, "answered_share": lat.size / sent,
        "send_rate_hz": sent / duration,
        "latency_p50_ms": float(np.percentile(lat, 50)),
        "latency_p99_ms": float(np.percentile(lat, 99)),
        "latency_max_ms": float(lat.max()),
        "solver_rss_mb_max": max(rss) if rss else float("nan"),
        "solver_exit": code, "summary": text,
    }


def bench_timer_output(duration, tmp):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from flrs_interfaces.msg import ContactForces

    proc, fh = _start_solver(["publish_rate:=1000.0", "command_timeout:=0.0"],
                             tmp / "solver2.log")
    rclpy.init()
    node = rclpy.create_node("bench_counter")
    times = []
    node.create_subscription(ContactForces, "contact_forces",
                             lambda m: times.append(time.perf_counter()),
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        deadline = time.monotonic() + 30
        while node.count_publishers("contact_forces") == 0 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        load = _load(["rate:=1000.0", f"duration:={duration}", "sequence:=random",
                      "count:=100000", "answer_timeout:=1.0"], tmp / "timer.csv", duration + 60)
        while load.poll() is None:
            ex.spin_once(timeout_sec=0.01)
        load.stdout.read()
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        code = _stop(proc, fh)
    t = np.array(times)
    # Steady state: the middle of the command run.
    lo, hi = t[0] + 0.25 * (t[-1] - t[0]), t[0] + 0.75 * (t[-1] - t[0])
    mid = t[(t >= lo) & (t <= hi)]
    rows = _rows(tmp / "timer.csv")
    answered = sum(r["outcome"] == "answered" for r in rows)
    return {"output_rate_hz": float((mid.size - 1) / (mid[-1] - mid[0])) if mid.size > 1 else 0.0,
            "commands": len(rows), "answered_share": answered / len(rows),
            "superseded": sum(r["outcome"] == "superseded" for r in rows),
            "lost": sum(r["outcome"] == "lost" for r in rows), "solver_exit": code}


def bench_service(n):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from flrs_interfaces.srv import SolveGrasp
    from flrs_ros.conversions import array_to_wrench
    from flrs_ros.solver_node import SolverNode

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    results = {}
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
                assert fut.done()
            d = np.array(dts[n // 10:]) * 1e3
            results[name] = {"p50_ms": float(np.percentile(d, 50)),
                             "p99_ms": float(np.percentile(d, 99))}
        finally:
            ex.shutdown()
            client_node.destroy_node()
            solver.destroy_node()
            rclpy.try_shutdown(context=ctx)
    return results


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="1 kHz run length [s]")
    ap.add_argument("--timer-duration", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--service-calls", type=int, default=3000)
    ap.add_argument("--skip", nargs="*", default=(), choices=("every", "timer", "service"))
    opts = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="flrs-bench-"))
    print(f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} out={tmp}")
    if "every" not in opts.skip:
        r = bench_answer_every(opts.duration, opts.rate, tmp)
        print(r.pop("summary"))
        print("answer_every_command:", {k: round(v, 4) if isinstance(v, float) else v
                                        for k, v in r.items()})
    if "timer" not in opts.skip:
        r = bench_timer_output(opts.timer_duration, tmp)
        print("timer mode, publish_rate 1000:", {k: round(v, 4) if isinstance(v, float) else v
                                                 for k, v in r.items()})
    if "service" not in opts.skip:
        print("in-process service round trip:", bench_service(opts.service_calls))


if __name__ == "__main__":
    main()

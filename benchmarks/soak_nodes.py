"""Bounded soak of solver_node: load, malformed input and faults together.

    python benchmarks/soak_nodes.py [--seconds 60] [--rate 500]

One solver_node process (answer_every_command) and one load_generator_node process
(``duration`` mode) run for ``--seconds``; meanwhile this process

* publishes malformed wrenches and geometries at a few per second (NaN, inf, 1e300,
  empty and oversized geometries, zero normals, bad friction and engagement, wrong
  frames) and sends malformed ``solve`` requests, and checks that each solver instance
  counts exactly those rejects in its diagnostics;
* calls ``solve`` from two clients (``--service-rate`` each) and checks every answer
  (W F = Q and the friction cones, plain numpy);
* changes the geometry (seed three-contact sphere <-> a four-contact grasp) every few
  seconds;
* stops the solver with SIGINT and later with SIGTERM and restarts it (exit code 0, no
  shared-memory files left behind by it).

At the end it prints the cases tried, the load held, the faults survived and anything
lost: commands unanswered outside the restart gaps, service calls without an answer,
answers that do not balance, solver callback errors.  Exit code 0 only if nothing was
lost.  Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, random
ROS_DOMAIN_ID); every child is stopped by its own PID (SIGINT, then SIGTERM).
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
    keep_dds_on_loopback,
    leaked_shm,
    node_command,
    ros_args,
)

keep_dds_on_loopback("flrs-soak-logs-")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

NAN, INF = float("nan"), float("inf")
SEED_P = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])
G4_P = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
GEOMETRIES = {3: (SEED_P, -SEED_P, np.full(3, 0.4)), 4: (G4_P, -G4_P, np.full(4, 0.5))}


def balances(m: int, forces, q, rtol=1e-7) -> bool:
    """W F = Q and every force in its cone, for the geometry with m contacts (numpy)."""
    P, N, mu = GEOMETRIES[m]
    F = np.asarray(forces, dtype=float).reshape(m, 3)
    w = np.concatenate([F.sum(axis=0), np.cross(P, F).sum(axis=0)])
    scale = max(np.linalg.norm(q), np.linalg.norm(F), 1e-12)
    if not np.allclose(w, q, atol=rtol * scale, rtol=0.0):
        return False
    n = N / np.linalg.norm(N, axis=1, keepdims=True)
    fn = np.sum(n * F, axis=1)
    ft = np.linalg.norm(F - fn[:, None] * n, axis=1)
    return bool(np.all(mu * fn - ft >= -1e-9 * scale))


def start_solver(log: Path, params) -> ChildProcess:
    """One solver_node process, ready; stopped by its PID (``stop_solver``)."""
    child = ChildProcess(
        ros_args(node_command("solver_node", "flrs_ros.solver_node"), params),
        child_env(),
        log,
        cwd=Path.cwd(),
    )
    if not child.wait_for("ready", 90.0):
        child.close()
        raise RuntimeError(f"solver_node did not start:\n{child.text()}")
    return child


def stop_solver(child: ChildProcess, sig):
    """Stop by ``sig``: (exit code or "hung", leaked shm segments, traceback in log?)."""
    code = child.stop(sig)
    return (
        ("hung" if code is None else code),
        leaked_shm(child.seen_shm),
        "Traceback" in child.text(),
    )


def bad_inputs(conv, ContactGeometry, SolveGrasp, WrenchStamped):
    """Malformed wrenches, geometries and requests (each must be rejected)."""
    wrenches = []
    good = [0.3, -0.2, 0.5, 0.05, 0.02, -0.04]
    for k in range(6):
        for value in (NAN, INF, -INF, 1e300):
            q = list(good)
            q[k] = value
            wrenches.append((q, ""))
    wrenches.append((good, "not_the_object_frame"))

    def geometry(P, N, mu, s=None):
        m = len(P)
        return conv.geometry_from_lists(
            np.ravel(P).tolist(),
            np.ravel(N).tolist(),
            np.broadcast_to(mu, (m,)).tolist(),
            engagement=[] if s is None else list(s),
            frame_id="object",
        )

    P, N = SEED_P, -SEED_P
    geometries = [
        ContactGeometry(),
        geometry(P[:1], N[:1], 0.4),
        geometry(P[[0, 0, 2]], N[[0, 0, 2]], 0.4),
    ]
    ring = np.stack([np.cos(np.arange(3000)), np.sin(np.arange(3000)), np.zeros(3000)], 1)
    geometries.append(geometry(ring, -ring, 0.4))
    for mu in (0.0, -1.0, NAN, 1e300):
        geometries.append(geometry(P, N, [0.4, mu, 0.4]))
    for s in (-0.1, 1.1, NAN):
        geometries.append(geometry(P, N, 0.4, [1.0, 1.0, s]))
    zero = N.copy()
    zero[1] = 0.0
    geometries.append(geometry(P, zero, 0.4))
    huge = P.copy()
    huge[0, 0] = 1e300
    geometries.append(geometry(huge, N, 0.4))

    requests = []
    for q, method in (
        ([0, 0, 1, 0, 0, NAN], ""),
        ([0, 0, 1e300, 0, 0, 0], ""),
        ([0, 0, 1, 0, 0, 0], "no_such_method"),
    ):
        req = SolveGrasp.Request()
        req.wrench = conv.array_to_wrench(np.zeros(6))
        w = req.wrench
        w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z = map(float, q)
        req.method = method
        requests.append(req)
    for g in geometries[1:5]:  # (empty contacts in a request mean "current geometry")
        req = SolveGrasp.Request()
        req.wrench = conv.array_to_wrench([0.1, 0.2, 0.3, 0.0, 0.0, 0.0])
        req.geometry = g
        requests.append(req)
    return wrenches, geometries, requests


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="length of the soak [s]")
    ap.add_argument("--rate", type=float, default=500.0, help="command rate [Hz]")
    ap.add_argument(
        "--service-rate",
        type=float,
        default=100.0,
        help="calls per second of each of the two service clients",
    )
    opts = ap.parse_args(argv)
    if not 15.0 <= opts.seconds <= 3600.0:
        ap.error("--seconds must be in [15, 3600]")

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from flrs_interfaces.msg import ContactGeometry
    from flrs_interfaces.srv import SolveGrasp
    from geometry_msgs.msg import WrenchStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from flrs_ros import conversions as conv

    tmp = Path(tempfile.mkdtemp(prefix="flrs-soak-"))
    print(
        f"soak: {opts.seconds:g} s, {opts.rate:g} Hz commands; "
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}; logs in {tmp}",
        flush=True,
    )
    params = [
        "answer_every_command:=true",
        "command_timeout:=0.5",
        "diagnostics_rate:=4.0",
        "max_contacts:=64",
    ]
    wrenches, geometries, requests = bad_inputs(conv, ContactGeometry, SolveGrasp, WrenchStamped)
    solvers = [start_solver(tmp / "solver0.log", params)]

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("soak", context=ctx)
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    wrench_pub = node.create_publisher(WrenchStamped, "wrench", reliable)
    geometry_pub = node.create_publisher(ContactGeometry, "contact_geometry", latched)
    diags = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, reliable)
    clients = [node.create_client(SolveGrasp, "solve") for _ in range(2)]
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)

    def spin_until(predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not predicate():
            executor.spin_once(timeout_sec=0.005)
        return predicate()

    def connected():
        return wrench_pub.get_subscription_count() > 0 and all(
            c.service_is_ready() for c in clients
        )

    if not spin_until(connected, 30.0):
        raise SystemExit("soak: the solver was not discovered")

    stats = {
        "bad_wrenches": 0,
        "bad_geometries": 0,
        "bad_requests": 0,
        "bad_requests_refused": 0,
        "geometry_changes": 0,
        "service_calls": 0,
        "service_answers": 0,
        "service_invalid": 0,
        "service_unanswered": 0,
        "reject_count_mismatch": 0,
        "callback_errors": 0,
        "restarts": 0,
        "unclean_exits": 0,
        "shm_left": 0,
        "service_in_fault": 0,
    }
    sent_bad = {"wrench": 0, "geometry": 0, "request": 0}  # to the current instance
    current_m = 3
    geometry_pub.publish(
        conv.geometry_from_lists(
            GEOMETRIES[3][0].ravel().tolist(),
            GEOMETRIES[3][1].ravel().tolist(),
            [0.4],
            frame_id="object",
        )
    )

    load_csv = tmp / "load.csv"
    load_duration = opts.seconds - 6.0
    load = subprocess.Popen(
        ros_args(
            node_command("load_generator_node", "flrs_ros.load_generator_node"),
            [
                f"rate:={opts.rate}",
                f"duration:={load_duration}",
                "sequence:=random",
                "count:=100000",
                "answer_timeout:=3.0",
                "gap_timeout:=0.3",
                f"output:={load_csv}",
                "discovery_timeout:=30.0",
            ],
        ),
        env=child_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )

    rng = np.random.default_rng(0)
    pending = {}  # client index -> (future, wrench, m at call time, started)
    next_call = [0.0, 0.0]
    t0 = time.monotonic()
    faults = [(0.40 * load_duration, signal.SIGINT), (0.70 * load_duration, signal.SIGTERM)]
    next_bad, next_geometry = t0 + 1.0, t0 + 4.0
    bad_i = 0

    def check_rejects(timeout=4.0):
        """The current instance's diagnostics count exactly what was sent to it."""
        start = len(diags)

        def matched():
            for arr in diags[start:]:
                values = {kv.key: kv.value for kv in arr.status[0].values}
                if (
                    int(values["rejected_wrench"]) == sent_bad["wrench"]
                    and int(values["rejected_geometry"]) == sent_bad["geometry"]
                    and int(values["rejected_request"]) == sent_bad["request"]
                ):
                    return values
            return None

        spin_until(lambda: matched() is not None, timeout)
        values = matched()
        if values is None:
            stats["reject_count_mismatch"] += 1
            last = (
                {}
                if not diags
                else {
                    kv.key: kv.value
                    for kv in diags[-1].status[0].values
                    if kv.key.startswith("rejected")
                }
            )
            print(f"soak: reject counts do not match {sent_bad}: {last}", flush=True)
        else:
            stats["callback_errors"] += int(values["callback_errors"])

    while load.poll() is None and time.monotonic() - t0 < opts.seconds + 60.0:
        now = time.monotonic()
        executor.spin_once(timeout_sec=0.002)
        # Service clients: one call in flight each, every answer checked.
        for c, client in enumerate(clients):
            entry = pending.get(c)
            if entry is not None:
                future, q, m, started = entry
                if future.done():
                    del pending[c]
                    response = future.result()
                    stats["service_answers"] += 1
                    n = len(response.result.forces)
                    if not (
                        response.success
                        and n in GEOMETRIES
                        and balances(n, [(f.x, f.y, f.z) for f in response.result.forces], q)
                    ):
                        stats["service_invalid"] += 1
                elif now - started > 5.0:
                    del pending[c]  # its solver instance went away; counted below
                    stats["service_unanswered"] += 1
            if c not in pending and now >= next_call[c] and client.service_is_ready():
                next_call[c] = now + 1.0 / opts.service_rate
                q = rng.uniform(-1.0, 1.0, 6)
                req = SolveGrasp.Request()
                req.wrench = conv.array_to_wrench(q)
                pending[c] = (client.call_async(req), q, current_m, now)
                stats["service_calls"] += 1
        # Malformed input, a few per second.
        if now >= next_bad and connected():
            next_bad = now + 0.25
            kind = bad_i % 3
            if kind == 0:
                q, frame = wrenches[(bad_i // 3) % len(wrenches)]
                msg = WrenchStamped()
                msg.header.frame_id = frame
                msg.header.stamp = conv.ns_to_time(time.time_ns())
                w = msg.wrench
                w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z = q
                wrench_pub.publish(msg)
                sent_bad["wrench"] += 1
                stats["bad_wrenches"] += 1
            elif kind == 1:
                diag_start = len(diags)
                geometry_pub.publish(geometries[(bad_i // 3) % len(geometries)])
                # The latched topic keeps one sample: restore the valid geometry next,
                # after the solver has taken the bad one.
                sent_bad["geometry"] += 1
                stats["bad_geometries"] += 1
                count = sent_bad["geometry"]

                def taken():
                    for arr in diags[diag_start:]:
                        v = {kv.key: kv.value for kv in arr.status[0].values}
                        if int(v["rejected_geometry"]) >= count:
                            return True
                    return False

                spin_until(taken, 2.0)
                P, N, mu = GEOMETRIES[current_m]
                geometry_pub.publish(
                    conv.geometry_from_lists(
                        P.ravel().tolist(), N.ravel().tolist(), mu.tolist(), frame_id="object"
                    )
                )
            else:
                req = requests[(bad_i // 3) % len(requests)]
                future = clients[0].call_async(req)
                spin_until(future.done, 5.0)
                sent_bad["request"] += 1
                stats["bad_requests"] += 1
                if future.done() and not future.result().success:
                    stats["bad_requests_refused"] += 1
            bad_i += 1
        # Geometry changes.
        if now >= next_geometry:
            next_geometry = now + 5.0
            current_m = 4 if current_m == 3 else 3
            P, N, mu = GEOMETRIES[current_m]
            geometry_pub.publish(
                conv.geometry_from_lists(
                    P.ravel().tolist(), N.ravel().tolist(), mu.tolist(), frame_id="object"
                )
            )
            stats["geometry_changes"] += 1
        # Faults: stop the solver, restart it.
        if faults and now - t0 >= faults[0][0]:
            _, sig = faults.pop(0)
            check_rejects()
            for c in list(pending):  # calls in flight when the solver goes away
                future, q, m, started = pending.pop(c)
                spin_until(future.done, 1.0)
                if future.done():
                    stats["service_answers"] += 1
                else:
                    stats["service_in_fault"] += 1
            code, left, traceback = stop_solver(solvers[-1], sig)
            stats["unclean_exits"] += int(code != 0 or traceback)
            stats["shm_left"] += len(left)
            print(
                f"soak: solver stopped by {signal.Signals(sig).name}: exit {code}, shm left {left}",
                flush=True,
            )
            stamp = time.monotonic()
            while time.monotonic() - stamp < 0.5:
                executor.spin_once(timeout_sec=0.01)
            solvers.append(start_solver(tmp / f"solver{len(solvers)}.log", params))
            sent_bad = {"wrench": 0, "geometry": 0, "request": 0}
            stats["restarts"] += 1
            spin_until(connected, 30.0)
    load_text = load.communicate(timeout=30)[0] if load.poll() is None else load.stdout.read()
    for future, _q, _m, _started in pending.values():
        spin_until(future.done, 5.0)
        if future.done():
            stats["service_answers"] += 1
        else:
            stats["service_unanswered"] += 1
    check_rejects()
    code, left, traceback = stop_solver(solvers[-1], signal.SIGINT)
    stats["unclean_exits"] += int(code != 0 or traceback)
    stats["shm_left"] += len(left)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)

    # The load generator's record: answered, lost in gaps (the restarts), lost elsewhere.
    with open(load_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    outcomes = [r["outcome"] for r in rows]
    answered = outcomes.count("answered")
    invalid = 0
    for r in rows:
        if r["outcome"] != "answered":
            continue
        m = sum(1 for k in r if k.endswith("_x") and k.startswith("f") and r[k] != "")
        q = [float(r[k]) for k in ("fx", "fy", "fz", "tx", "ty", "tz")]
        F = [[float(r[f"f{j}_{a}"]) for a in "xyz"] for j in range(m)]
        if r["converged"] != "1" or m not in GEOMETRIES or not balances(m, F, q):
            invalid += 1
    gap_lines = [line for line in load_text.splitlines() if line.startswith("gaps")]
    lost_total = outcomes.count("lost")
    gap_commands = 0
    for line in gap_lines:
        if "commands lost" in line:
            gap_commands = int(line.split(",")[1].split()[0])
    lost_outside = lost_total - gap_commands
    superseded = outcomes.count("superseded")

    print("\nsoak summary")
    print("------------")
    print(
        f"cases tried      {stats['bad_wrenches']} malformed wrenches, "
        f"{stats['bad_geometries']} malformed geometries, {stats['bad_requests']} malformed "
        f"requests ({stats['bad_requests_refused']} refused), "
        f"{stats['geometry_changes']} geometry changes, {stats['service_calls']} service calls"
    )
    print(
        f"load held        {len(rows)} commands at {opts.rate:g} Hz, {answered} answered, "
        f"{invalid} invalid answers; {stats['service_answers']} service answers, "
        f"{stats['service_invalid']} invalid"
    )
    print(
        f"faults survived  {stats['restarts']} restarts (SIGINT, SIGTERM), "
        f"{stats['unclean_exits']} unclean exits, {stats['shm_left']} shm files left; "
        f"{gap_lines[0] if gap_lines else 'gaps: none reported'}"
    )
    lost = {
        "commands lost outside restart gaps": lost_outside,
        "commands superseded (answer_every_command: must be 0)": superseded,
        "invalid command answers": invalid,
        "service calls unanswered": stats["service_unanswered"],
        "invalid service answers": stats["service_invalid"],
        "malformed requests not refused": stats["bad_requests"] - stats["bad_requests_refused"],
        "reject counts not matching": stats["reject_count_mismatch"],
        "solver callback errors": stats["callback_errors"],
    }
    bad = {k: v for k, v in lost.items() if v}
    print(
        "anything lost    "
        + ("nothing" if not bad else "; ".join(f"{k}: {v}" for k, v in bad.items()))
    )
    print(
        f"(in restart gaps, by design: {gap_commands} commands, "
        f"{stats['service_in_fault']} service calls in flight at a stop)"
    )
    ok = not bad and stats["unclean_exits"] == 0 and stats["shm_left"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())

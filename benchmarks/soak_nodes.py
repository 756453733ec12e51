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


#: Solver parameters of the soak.
SOLVER_PARAMS = [
    "answer_every_command:=true",
    "command_timeout:=0.5",
    "diagnostics_rate:=4.0",
    "max_contacts:=64",
]
#: Counters of what the soak tried and what went wrong (printed in the summary).
STATS = (
    "bad_wrenches",
    "bad_geometries",
    "bad_requests",
    "bad_requests_refused",
    "geometry_changes",
    "service_calls",
    "service_answers",
    "service_invalid",
    "service_unanswered",
    "reject_count_mismatch",
    "callback_errors",
    "restarts",
    "unclean_exits",
    "shm_left",
    "service_in_fault",
)


def parse_args(argv):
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
    return opts


def start_load(opts, load_csv: Path, load_duration: float) -> subprocess.Popen:
    """The load_generator_node process (``duration`` mode, random wrenches)."""
    return subprocess.Popen(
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


class Soak:
    """This process's side of the soak: an rclpy node with the wrench and geometry
    publishers, the diagnostics subscription and two ``solve`` clients, the solver
    instances started so far, and the counters (``stats``)."""

    def __init__(self, opts, tmp: Path):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from flrs_interfaces.msg import ContactGeometry
        from flrs_interfaces.srv import SolveGrasp
        from geometry_msgs.msg import WrenchStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from flrs_ros import conversions as conv

        self.rclpy, self.conv, self.SolveGrasp, self.WrenchStamped = (
            rclpy,
            conv,
            SolveGrasp,
            WrenchStamped,
        )
        self.opts, self.tmp = opts, tmp
        self.wrenches, self.geometries, self.requests = bad_inputs(
            conv, ContactGeometry, SolveGrasp, WrenchStamped
        )
        self.solvers = [start_solver(tmp / "solver0.log", SOLVER_PARAMS)]
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("soak", context=self.ctx)
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.wrench_pub = self.node.create_publisher(WrenchStamped, "wrench", reliable)
        self.geometry_pub = self.node.create_publisher(ContactGeometry, "contact_geometry", latched)
        self.diags = []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, reliable)
        self.clients = [self.node.create_client(SolveGrasp, "solve") for _ in range(2)]
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.stats = dict.fromkeys(STATS, 0)
        self.sent_bad = {"wrench": 0, "geometry": 0, "request": 0}  # to the current instance
        self.current_m = 3
        self.rng = np.random.default_rng(0)
        self.pending = {}  # client index -> (future, wrench, m at call time, started)
        self.next_call = [0.0, 0.0]
        self.bad_i = 0

    def spin_until(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not predicate():
            self.executor.spin_once(timeout_sec=0.005)
        return predicate()

    def connected(self):
        return self.wrench_pub.get_subscription_count() > 0 and all(
            c.service_is_ready() for c in self.clients
        )

    def publish_geometry(self, m: int) -> None:
        """The valid geometry with ``m`` contacts, on the latched topic."""
        P, N, mu = GEOMETRIES[m]
        self.geometry_pub.publish(
            self.conv.geometry_from_lists(
                P.ravel().tolist(), N.ravel().tolist(), mu.tolist(), frame_id="object"
            )
        )

    def _rejects_seen(self, start: int):
        """The first diagnostics values since report ``start`` that count exactly the
        malformed inputs sent to the current instance, or None."""
        sent = self.sent_bad
        for arr in self.diags[start:]:
            values = {kv.key: kv.value for kv in arr.status[0].values}
            if all(int(values[f"rejected_{kind}"]) == n for kind, n in sent.items()):
                return values
        return None

    def check_rejects(self, timeout=4.0):
        """The current instance's diagnostics count exactly what was sent to it."""
        start = len(self.diags)
        self.spin_until(lambda: self._rejects_seen(start) is not None, timeout)
        values = self._rejects_seen(start)
        if values is not None:
            self.stats["callback_errors"] += int(values["callback_errors"])
            return
        self.stats["reject_count_mismatch"] += 1
        last = {}
        if self.diags:
            last = {
                kv.key: kv.value
                for kv in self.diags[-1].status[0].values
                if kv.key.startswith("rejected")
            }
        print(f"soak: reject counts do not match {self.sent_bad}: {last}", flush=True)

    def service_step(self, now: float) -> None:
        """Service clients: one call in flight each, every answer checked."""
        stats = self.stats
        for c, client in enumerate(self.clients):
            entry = self.pending.get(c)
            if entry is not None:
                future, q, _m, started = entry
                if future.done():
                    del self.pending[c]
                    response = future.result()
                    stats["service_answers"] += 1
                    forces = [(f.x, f.y, f.z) for f in response.result.forces]
                    n = len(forces)
                    if not (response.success and n in GEOMETRIES and balances(n, forces, q)):
                        stats["service_invalid"] += 1
                elif now - started > 5.0:
                    del self.pending[c]  # its solver instance went away; counted below
                    stats["service_unanswered"] += 1
            if c not in self.pending and now >= self.next_call[c] and client.service_is_ready():
                self.next_call[c] = now + 1.0 / self.opts.service_rate
                q = self.rng.uniform(-1.0, 1.0, 6)
                req = self.SolveGrasp.Request()
                req.wrench = self.conv.array_to_wrench(q)
                self.pending[c] = (client.call_async(req), q, self.current_m, now)
                stats["service_calls"] += 1

    def send_bad(self) -> None:
        """One malformed input: a wrench, a geometry or a request, in turn."""
        kind, k = self.bad_i % 3, self.bad_i // 3
        self.bad_i += 1
        if kind == 0:
            self._bad_wrench(*self.wrenches[k % len(self.wrenches)])
        elif kind == 1:
            self._bad_geometry(self.geometries[k % len(self.geometries)])
        else:
            self._bad_request(self.requests[k % len(self.requests)])

    def _bad_wrench(self, q, frame: str) -> None:
        msg = self.WrenchStamped()
        msg.header.frame_id = frame
        msg.header.stamp = self.conv.ns_to_time(time.time_ns())
        w = msg.wrench
        w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z = q
        self.wrench_pub.publish(msg)
        self.sent_bad["wrench"] += 1
        self.stats["bad_wrenches"] += 1

    def _bad_geometry(self, geometry) -> None:
        diag_start = len(self.diags)
        self.geometry_pub.publish(geometry)
        # The latched topic keeps one sample: restore the valid geometry next, after the
        # solver has taken the bad one.
        self.sent_bad["geometry"] += 1
        self.stats["bad_geometries"] += 1
        count = self.sent_bad["geometry"]

        def taken():
            for arr in self.diags[diag_start:]:
                v = {kv.key: kv.value for kv in arr.status[0].values}
                if int(v["rejected_geometry"]) >= count:
                    return True
            return False

        self.spin_until(taken, 2.0)
        self.publish_geometry(self.current_m)

    def _bad_request(self, req) -> None:
        future = self.clients[0].call_async(req)
        self.spin_until(future.done, 5.0)
        self.sent_bad["request"] += 1
        self.stats["bad_requests"] += 1
        if future.done() and not future.result().success:
            self.stats["bad_requests_refused"] += 1

    def change_geometry(self) -> None:
        """Seed three-contact sphere <-> the four-contact grasp."""
        self.current_m = 4 if self.current_m == 3 else 3
        self.publish_geometry(self.current_m)
        self.stats["geometry_changes"] += 1

    def _settle_pending(self, answered: str, unanswered: str, timeout: float) -> None:
        """Wait for the calls in flight; count each as ``answered`` or ``unanswered``."""
        for c in list(self.pending):
            future = self.pending.pop(c)[0]
            self.spin_until(future.done, timeout)
            self.stats[answered if future.done() else unanswered] += 1

    def _stop_solver(self, sig) -> tuple:
        code, left, traceback = stop_solver(self.solvers[-1], sig)
        self.stats["unclean_exits"] += int(code != 0 or traceback)
        self.stats["shm_left"] += len(left)
        return code, left

    def fault(self, sig) -> None:
        """Stop the solver by ``sig`` (reject counts checked first), restart it."""
        self.check_rejects()
        self._settle_pending("service_answers", "service_in_fault", 1.0)
        code, left = self._stop_solver(sig)
        print(
            f"soak: solver stopped by {signal.Signals(sig).name}: exit {code}, shm left {left}",
            flush=True,
        )
        stamp = time.monotonic()
        while time.monotonic() - stamp < 0.5:
            self.executor.spin_once(timeout_sec=0.01)
        log = self.tmp / f"solver{len(self.solvers)}.log"
        self.solvers.append(start_solver(log, SOLVER_PARAMS))
        self.sent_bad = {"wrench": 0, "geometry": 0, "request": 0}
        self.stats["restarts"] += 1
        self.spin_until(self.connected, 30.0)

    def run(self, load: subprocess.Popen, load_duration: float) -> str:
        """Drive everything until the load generator exits; returns its output."""
        t0 = time.monotonic()
        faults = [(0.40 * load_duration, signal.SIGINT), (0.70 * load_duration, signal.SIGTERM)]
        next_bad, next_geometry = t0 + 1.0, t0 + 4.0
        while load.poll() is None and time.monotonic() - t0 < self.opts.seconds + 60.0:
            now = time.monotonic()
            self.executor.spin_once(timeout_sec=0.002)
            self.service_step(now)
            if now >= next_bad and self.connected():  # malformed input, a few per second
                next_bad = now + 0.25
                self.send_bad()
            if now >= next_geometry:
                next_geometry = now + 5.0
                self.change_geometry()
            if faults and now - t0 >= faults[0][0]:
                self.fault(faults.pop(0)[1])
        return load.communicate(timeout=30)[0] if load.poll() is None else load.stdout.read()

    def close(self) -> None:
        """Settle the last calls, check the last instance's counts, stop everything."""
        self._settle_pending("service_answers", "service_unanswered", 5.0)
        self.check_rejects()
        self._stop_solver(signal.SIGINT)
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def load_record(load_csv: Path, load_text: str) -> dict:
    """The load generator's record: commands, answered, answers that do not balance,
    lost in the restart gaps and elsewhere, superseded; and its ``gaps`` summary line."""
    with open(load_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    outcomes = [r["outcome"] for r in rows]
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
    gap_commands = 0
    for line in gap_lines:
        if "commands lost" in line:
            gap_commands = int(line.split(",")[1].split()[0])
    return {
        "commands": len(rows),
        "answered": outcomes.count("answered"),
        "invalid": invalid,
        "gap_commands": gap_commands,
        "lost_outside": outcomes.count("lost") - gap_commands,
        "superseded": outcomes.count("superseded"),
        "gap_line": gap_lines[0] if gap_lines else "gaps: none reported",
    }


def summarize(stats: dict, record: dict, rate: float) -> bool:
    """Print the summary; True if nothing was lost and every exit was clean."""
    print("\nsoak summary")
    print("------------")
    print(
        f"cases tried      {stats['bad_wrenches']} malformed wrenches, "
        f"{stats['bad_geometries']} malformed geometries, {stats['bad_requests']} malformed "
        f"requests ({stats['bad_requests_refused']} refused), "
        f"{stats['geometry_changes']} geometry changes, {stats['service_calls']} service calls"
    )
    print(
        f"load held        {record['commands']} commands at {rate:g} Hz, "
        f"{record['answered']} answered, {record['invalid']} invalid answers; "
        f"{stats['service_answers']} service answers, {stats['service_invalid']} invalid"
    )
    print(
        f"faults survived  {stats['restarts']} restarts (SIGINT, SIGTERM), "
        f"{stats['unclean_exits']} unclean exits, {stats['shm_left']} shm files left; "
        f"{record['gap_line']}"
    )
    lost = {
        "commands lost outside restart gaps": record["lost_outside"],
        "commands superseded (answer_every_command: must be 0)": record["superseded"],
        "invalid command answers": record["invalid"],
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
        f"(in restart gaps, by design: {record['gap_commands']} commands, "
        f"{stats['service_in_fault']} service calls in flight at a stop)"
    )
    return not bad and stats["unclean_exits"] == 0 and stats["shm_left"] == 0


def main(argv=None) -> int:
    opts = parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="flrs-soak-"))
    print(
        f"soak: {opts.seconds:g} s, {opts.rate:g} Hz commands; "
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}; logs in {tmp}",
        flush=True,
    )
    soak = Soak(opts, tmp)
    if not soak.spin_until(soak.connected, 30.0):
        raise SystemExit("soak: the solver was not discovered")
    soak.publish_geometry(3)
    load_csv, load_duration = tmp / "load.csv", opts.seconds - 6.0
    load = start_load(opts, load_csv, load_duration)
    load_text = soak.run(load, load_duration)
    soak.close()
    return 0 if summarize(soak.stats, load_record(load_csv, load_text), opts.rate) else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""load_generator_node: sequences, CSV, summary, and runs against an in-process solver."""

from __future__ import annotations

import csv
import math
import time

import numpy as np
import pytest
from conftest import SEED_FRICTION, SEED_NORMALS, SEED_POSITIONS, WAIT_S, assert_balances
from flrs_interfaces.msg import ContactForces
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from flrs_ros import load_generator_node as lg

#: _run's deadline, with room for the test's own set-up.
pytestmark = pytest.mark.timeout(3 * WAIT_S)


# --------------------------------------------------------------------------------------
# Pure helpers
# --------------------------------------------------------------------------------------


def test_planar_sequence_is_the_seeds():
    q = lg.planar_wrenches()
    assert q.shape == (72, 6)
    for i in (1, 18, 36, 72):
        t = i * math.pi / 36
        np.testing.assert_allclose(q[i - 1], [math.cos(t), math.sin(t), 0, 0, 0, 0], atol=1e-15)


def test_random_sequence_is_seeded_and_bounded():
    a, b = lg.random_wrenches(500, seed=7), lg.random_wrenches(500, seed=7)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (500, 6) and np.all(np.abs(a) <= 1.0)
    assert not np.array_equal(a, lg.random_wrenches(500, seed=8))


def test_read_wrench_csv(tmp_path):
    path = tmp_path / "w.csv"
    path.write_text("fx,fy,fz,tx,ty,tz\n# comment\n1,2,3,4,5,6\n\n0.5, 0, 0, 0, 0, -1\n")
    np.testing.assert_array_equal(
        lg.read_wrench_csv(path), [[1, 2, 3, 4, 5, 6], [0.5, 0, 0, 0, 0, -1]]
    )
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2,3\n")
    with pytest.raises(ValueError, match="bad.csv:1"):
        lg.read_wrench_csv(bad)
    nan = tmp_path / "nan.csv"
    nan.write_text("1,2,3,4,5,nan\n")
    with pytest.raises(ValueError, match="finite"):
        lg.read_wrench_csv(nan)


def test_classify_tells_superseded_from_lost():
    recs = [lg._Record(i, i, np.zeros(6), i + 1, 0.0) for i in range(5)]
    recs[1].received = 1.0
    recs[3].received = 2.0
    lg.classify(recs)
    outcomes = [("answered" if r.received is not None else r.outcome) for r in recs]
    assert outcomes == ["superseded", "answered", "superseded", "answered", "lost"]


# --------------------------------------------------------------------------------------
# Runs in one process
# --------------------------------------------------------------------------------------


def _generator(ctx, tmp_path, **params):
    params.setdefault("output", str(tmp_path / "out.csv"))
    params.setdefault("start_delay", 0.0)
    # A deadline for the trailing answers, not a speed: the generator finishes as soon
    # as its last command is answered (half of _run's, so that it reports first).
    params.setdefault("answer_timeout", WAIT_S / 2)
    return lg.LoadGeneratorNode(
        context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
    )


def _run(ctx, nodes, gen, timeout=WAIT_S):
    executor = SingleThreadedExecutor(context=ctx)
    for n in nodes:
        executor.add_node(n)
    deadline = time.monotonic() + timeout
    while not gen.done and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    executor.shutdown()
    assert gen.done, "load generator did not finish"


def _read(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_planar_run_topic_answer_every_command(ros_context, solver, tmp_path, capsys):
    s = solver(answer_every_command=True, command_timeout=0.0)
    gen = _generator(ros_context, tmp_path, rate=200.0)
    _run(ros_context, [s, gen], gen)
    assert gen.exit_code == 0
    summary = gen.summary
    assert summary["sent"] == 72 and summary["answered"] == 72 and summary["unanswered"] == 0
    assert summary["converged"] == 72
    rows = _read(tmp_path / "out.csv")
    assert len(rows) == 72 and all(r["outcome"] == "answered" for r in rows)
    for r in rows:
        q = [float(r[k]) for k in ("fx", "fy", "fz", "tx", "ty", "tz")]
        F = np.array([[float(r[f"f{j}_{a}"]) for a in "xyz"] for j in range(3)])
        assert r["converged"] == "1" and r["status_name"] == "converged"
        assert_balances(SEED_POSITIONS, SEED_NORMALS, SEED_FRICTION, F, q)
        assert float(r["latency_s"]) > 0.0
    assert len({r["stamp_ns"] for r in rows}) == 72  # unique stamps
    out = capsys.readouterr().out
    for word in (
        "sent",
        "answered",
        "superseded",
        "converged",
        "iterations",
        "norm of F",
        "latency",
        "p99",
        str(tmp_path / "out.csv"),
    ):
        assert word in out


def test_timer_mode_reports_superseded_not_lost(ros_context, solver, tmp_path):
    s = solver(answer_every_command=False, publish_rate=20.0, command_timeout=0.0)
    # gap_timeout: answers further apart than this, with unanswered commands between,
    # would be a "gap" (lost, not superseded); a stall of this busy machine is not one.
    gen = _generator(ros_context, tmp_path, rate=400.0, repeat=2, gap_timeout=WAIT_S)
    _run(ros_context, [s, gen], gen)
    summary = gen.summary
    assert summary["sent"] == 144
    assert summary["superseded"] > 0
    assert summary["answered"] + summary["superseded"] == 144
    assert summary["lost"] == 0
    assert gen.records[-1].received is not None  # the last command is always answered


def test_service_mode_random_sequence(ros_context, solver, tmp_path):
    count = 40  # more than rclpy's default 10 waiting requests: see qos.SOLVE_SERVICE
    s = solver()
    gen = _generator(
        ros_context,
        tmp_path,
        mode="service",
        sequence="random",
        count=count,
        seed=3,
        rate=200.0,
        method="flrs",
    )
    _run(ros_context, [s, gen], gen)
    assert gen.exit_code == 0
    assert gen.summary["answered"] == count
    rows = _read(tmp_path / "out.csv")
    np.testing.assert_allclose(
        [[float(r[k]) for k in ("fx", "fy", "fz", "tx", "ty", "tz")] for r in rows],
        lg.random_wrenches(count, seed=3),
    )
    assert all(r["method"] == "flrs" for r in rows if r["status_name"] != "")


def test_csv_sequence_and_duration(ros_context, solver, tmp_path):
    src = tmp_path / "seq.csv"
    src.write_text("0,0,1,0,0,0\n1,0,0,0,0,0\n0,1,0,0,0,0\n")
    s = solver(answer_every_command=True)
    rate, duration = 100.0, 1.0
    gen = _generator(
        ros_context, tmp_path, sequence="csv", csv_path=str(src), rate=rate, duration=duration
    )
    _run(ros_context, [s, gen], gen)
    summary = gen.summary
    # It stops after `duration`: never more than its schedule allows (rate x duration,
    # and the first command at once); how many fewer a busy machine sends is not this
    # test's business, as long as the sequence has wrapped round.
    assert 4 <= summary["sent"] <= int(rate * duration) + 1
    assert summary["answered"] == summary["sent"]
    assert [r.seq_index for r in gen.records[:4]] == [0, 1, 2, 0]


def test_default_output_under_results(ros_context, solver, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    gen = lg.LoadGeneratorNode(context=ros_context)
    assert gen.output_path.parent == tmp_path / "results"
    assert gen.output_path.suffix == ".csv"
    gen.destroy_node()


@pytest.mark.parametrize("mode", ["topic", "service"])
def test_waits_for_a_configured_solver_to_be_activated(ros_context, solver, tmp_path, mode):
    """A lifecycle solver that is configured but inactive has its topics and service
    already: the generator must not start on it (every command would go unanswered),
    but ask its state, wait, and start once a manager activates it."""
    s = solver(autostart=False, answer_every_command=True, command_timeout=0.0)
    gen = _generator(ros_context, tmp_path, rate=200.0, mode=mode)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(s)
    executor.add_node(gen)
    s.trigger_configure()
    deadline = time.monotonic() + WAIT_S
    while "inactive" not in gen._lifecycle_said.values() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert "inactive" in gen._lifecycle_said.values(), "the generator never asked the state"
    for _ in range(10):  # a few more discovery ticks: still nothing sent
        executor.spin_once(timeout_sec=0.05)
    assert gen._sent == 0 and not gen.done
    s.trigger_activate()
    while not gen.done and time.monotonic() < deadline + WAIT_S:
        executor.spin_once(timeout_sec=0.05)
    executor.shutdown()
    assert gen.done and gen.exit_code == 0
    assert gen.summary["answered"] == 72 and gen.summary["converged"] == 72


def test_no_solver_gives_clear_error(ros_context, tmp_path, capfd):
    gen = _generator(ros_context, tmp_path, discovery_timeout=0.3)
    _run(ros_context, [gen], gen)
    assert gen.exit_code == lg.EXIT_SETUP
    assert not (tmp_path / "out.csv").exists()
    # The error is logged (rcutils writes to stderr: caplog cannot see it) with a hint.
    out, err = capfd.readouterr()
    (line,) = [x for x in (out + err).splitlines() if "no solver found" in x]
    assert "[ERROR]" in line and "ROS_DOMAIN_ID" in line, line


class _Mute(Node):
    """Looks like a solver on the graph but never answers a command."""

    def __init__(self, ctx):
        super().__init__("mute_solver", context=ctx)
        self.create_subscription(WrenchStamped, "wrench", lambda m: None, 10)
        self.pub = self.create_publisher(ContactForces, "contact_forces", 10)


def test_exit_code_when_solver_never_answers(ros_context, tmp_path):
    mute = _Mute(ros_context)
    gen = _generator(ros_context, tmp_path, rate=500.0, answer_timeout=0.3)
    _run(ros_context, [mute, gen], gen)
    assert gen.exit_code == lg.EXIT_NO_ANSWER
    assert gen.summary["answered"] == 0 and gen.summary["lost"] == 72
    assert len(_read(tmp_path / "out.csv")) == 72
    mute.destroy_node()


def test_bad_sequence_parameter_raises(ros_context, tmp_path):
    with pytest.raises(ValueError, match="sequence"):
        _generator(ros_context, tmp_path, sequence="spiral")
    with pytest.raises(ValueError, match="csv_path"):
        _generator(ros_context, tmp_path, sequence="csv")

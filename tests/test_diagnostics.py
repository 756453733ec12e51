"""solver_node's diagnostics report as pure functions (flrs_ros.diagnostics): no rclpy."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import pytest

from flrs_ros import diagnostics as d

S = 1_000_000_000  # ns per s


def window(solves=0, converged=0, **kw) -> d.Window:
    w = d.Window()
    w.solves, w.converged = solves, converged
    for k, v in kw.items():
        setattr(w, k, v)
    return w


def command(origin_s=9.9, received_s=None, rejected=""):
    origin = int(origin_s * S)
    received = origin if received_s is None else int(received_s * S)
    return SimpleNamespace(origin_ns=origin, received_ns=received, rejected=rejected)


def state(**kw) -> d.SolverState:
    base = dict(
        now_ns=10 * S,
        window=window(),
        method="auto",
        lifecycle_state="active",
        active=True,
        contacts=3,
        frame_id="object",
        geometry_ns=5 * S,
        command=command(),
        command_timeout=0.5,
        last_status="converged",
        last_converged=True,
    )
    base.update(kw)
    return d.SolverState(**base)


def test_the_module_imports_without_rclpy():
    code = (
        "import sys, flrs_ros.diagnostics; "
        "sys.exit(any(m == 'rclpy' or m.startswith('rclpy.') for m in sys.modules))"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_levels_are_the_diagnostic_status_bytes():
    assert (d.OK, d.WARN, d.ERROR, d.STALE) == (b"\x00", b"\x01", b"\x02", b"\x03")


@pytest.mark.parametrize(
    "changes, level, message",
    [
        ({}, d.OK, "0 solves, all converged"),
        ({"window": window(4, 4)}, d.OK, "4 solves, all converged"),
        ({"contacts": None}, d.ERROR, "no geometry"),
        ({"window": window(4, 4, errors=2)}, d.ERROR, "2 solver errors"),
        ({"last_status": "solver_error", "last_converged": False}, d.ERROR, "0 solver errors"),
        ({"active": False, "lifecycle_state": "inactive"}, d.OK, "inactive: not publishing"),
        ({"command": None}, d.OK, "idle: no wrench command yet"),
        ({"command": command(origin_s=8.75)}, d.STALE, "command 1.25 s old"),
        ({"command": command(origin_s=1.0), "command_timeout": 0.0}, d.OK, "all converged"),
        ({"window": window(4, 3)}, d.WARN, "converged 75% of 4 solves"),
        ({"last_status": "not_converged", "last_converged": False}, d.WARN, "last result "),
        ({"window": window(2, 2, rejected=3)}, d.WARN, "3 inputs rejected"),
        ({"command": command(rejected="NaN")}, d.WARN, "latest command rejected"),
    ],
)
def test_level_and_message_follow_the_rules_in_order(changes, level, message):
    got_level, text = d.level_and_message(state(**changes))
    assert got_level == level
    assert message in text


def test_an_error_outranks_inactive_and_stale():
    s = state(contacts=None, active=False, command=command(origin_s=0.0))
    assert d.level_and_message(s) == (d.ERROR, "no geometry")


def test_every_warning_reason_is_named():
    s = state(window=window(5, 4, rejected=2), command=command(rejected="frame"))
    level, text = d.level_and_message(s)
    assert level == d.WARN
    assert text == "converged 80% of 5 solves; 2 inputs rejected; latest command rejected"


def test_unmatched_peers_raise_ok_to_warn_and_are_named():
    s = state(unmatched={"wrench publishers": 2})
    level, text = d.level_and_message(s)
    assert level == d.WARN
    assert text.endswith("; 2 wrench publishers not matched (incompatible QoS or type?)")
    stale = state(command=command(origin_s=0.0), unmatched={"wrench publishers": 1})
    assert d.level_and_message(stale)[0] == d.STALE  # not lowered to WARN


def test_values_report_the_window_and_the_totals():
    w = window(4, 3, iterations_sum=10, iterations_max=5, time_sum=0.002, time_max=0.001)
    w.fallbacks = 1
    s = state(
        window=w,
        solves_total=40,
        fallbacks_total=2,
        commands_received=7,
        rejected={"wrench": 1, "geometry": 2, "request": 0, "parameter": 0},
        last_reason={"wrench": "NaN", "geometry": "", "request": "", "parameter": ""},
        clock_notes={"zero_stamp": 1, "future_stamp": 0, "past_stamp": 3},
        command=command(origin_s=9.5, received_s=9.6),
        unmatched={"contact_forces subscribers": 4},
        callback_errors=6,
    )
    values = dict(d.values(s))
    expected = {
        "contacts": "3",
        "solves": "4",
        "converged_share": "0.7500",
        "iterations_mean": "2.5",
        "iterations_max": "5",
        "solve_time_mean_ms": "0.5",
        "solve_time_max_ms": "1",
        "fallbacks": "1",
        "fallbacks_total": "2",
        "solves_total": "40",
        "rejected_geometry": "2",
        "rejected_inputs": "3",
        "last_rejected_wrench": "NaN",
        "command_age_from": "header.stamp",
        "command_age_s": "0.5000",
        "geometry_age_s": "5.0000",
        "commands_stamped_by_another_clock": "3",
        "callback_errors": "6",
        "unmatched_forces_subscribers": "4",
        "unmatched_wrench_publishers": "0",
    }
    assert {k: values[k] for k in expected} == expected


def test_values_without_solves_geometry_or_command_say_so():
    s = state(contacts=None, command=None, geometry_ns=None, last_status=None)
    values = dict(d.values(s))
    for key in ("converged_share", "iterations_mean", "solve_time_mean_ms", "command_age_s"):
        assert values[key] == "n/a", key
    assert values["geometry_age_s"] == "n/a"
    assert values["contacts"] == "0"
    assert values["command_age_from"] == "none"
    assert values["last_status"] == "none"
    keys = [k for k, _ in d.values(s)]
    assert len(keys) == len(set(keys)) == 36


def test_a_command_timed_from_its_receipt_says_so():
    values = dict(d.values(state(command=command(origin_s=9.0, received_s=9.0))))
    assert values["command_age_from"] == "receipt"


def test_window_record_counts_solves():
    w = d.Window()
    w.record(True, 3, 0.002, 0)
    w.record(False, 7, 0.001, 2)
    assert (w.solves, w.converged, w.iterations_sum, w.iterations_max) == (2, 1, 10, 7)
    assert w.time_sum == pytest.approx(0.003) and w.time_max == 0.002
    assert w.fallbacks == 2 and w.converged_share == 0.5
    assert d.Window().converged_share is None

"""The benchmark and soak scripts still run and print their tables (smoke test).

They are measurements, not tests of speed: nothing here asserts a floor, and a floor
missed on a busy machine does not fail a script (it prints ``floor ...: NOT met`` and
exits 0; ``--strict`` makes it exit 1).  What would break: an API change that leaves a
script behind, a table that loses a row or a column, a floor no longer reported, or a
soak that finds an invalid result claimed valid (soak_core exits 1 then).
"""

import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
NUMBER = re.compile(r"-?\d[\d,]*(?:\.\d+)?")


def _run(script, *args, timeout=240, check=True):
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / script), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if check:
        assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    return out


def _floor_verdicts(text):
    """``{floor text: met}`` for every ``floor ...: met`` / ``floor ...: NOT met`` line."""
    verdicts = {}
    for line in text.splitlines():
        m = re.match(r"^floor\b\s*:?\s*(.+?): (met|NOT met)\b", line.strip())
        if m:
            verdicts[m.group(1)] = m.group(2) == "met"
    return verdicts


def _flrs_table(text):
    """The rows of bench_flrs's table by grasp: ``{m: [numbers]}``."""
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.split("|")]
        if len(cells) == 6 and cells[0].isdigit():
            rows[int(cells[0])] = NUMBER.findall("|".join(cells[1:]))
    return rows


BENCH_FLRS_FLOORS = ("median FLRS", "Clarabel/FLRS", "batch", "tuned/seed time per update")


def _check_flrs_output(text):
    assert "FLRS med us" in text and "Clarabel med us" in text, text
    rows = _flrs_table(text)
    assert sorted(rows) == [3, 4, 5], text
    for m, numbers in rows.items():
        # FLRS med/p99, Clarabel med/p99, ratio, batch72, batch7200, converged, 72, max it
        assert len(numbers) == 10, (m, numbers)
        assert numbers[7:9] == ["72", "72"], f"{m} contacts: not all 72 converged\n{text}"
    verdicts = _floor_verdicts(text)
    for name in BENCH_FLRS_FLOORS:
        assert [k for k in verdicts if k.startswith(name)], f"floor '{name}' not printed\n{text}"
    assert "answers : all 72 wrenches converge at every grasp: yes" in text, text
    return verdicts


@pytest.mark.timeout(300)
def test_bench_flrs_prints_its_table():
    """It runs as documented, exits 0 whatever the machine's speed, prints every row."""
    _check_flrs_output(_run("bench_flrs.py").stdout)


@pytest.mark.timeout(300)
def test_bench_flrs_strict_exits_1_exactly_when_a_floor_is_missed():
    out = _run("bench_flrs.py", "--strict", "--rounds", "1", check=False)
    verdicts = _check_flrs_output(out.stdout)
    assert out.returncode == (0 if all(verdicts.values()) else 1), out.stdout + out.stderr


EXACT_FLOORS = (
    "cold median <= 10 us for m <= 5",
    "cold median <= 30 us for m = 10",
    "p99 <= 100 us for every m",
    "warm median <= 3 us (every m)",
    ">= 5x faster than min(Clarabel, QOCO) at every m",
)


def _check_exact_output(text):
    for word in ("optimal", "clarabel", "clar raw", "qoco raw", "ratio", "warm", "fallbacks"):
        assert word in text, f"column '{word}' missing\n{text}"
    rows = {}
    for line in text.splitlines():
        parts = line.split()
        if parts and parts[0].isdigit() and "/" in line:
            rows[int(parts[0])] = NUMBER.findall(line)
    assert sorted(rows) == list(range(3, 11)), text
    for m, numbers in rows.items():
        # m, n, 4 x (median, p99), ratio, warm, w.max, w.p99, w.it, fallbacks of scanned
        assert len(numbers) == 17, (m, numbers)
    for m in (3, 5, 10):
        assert re.search(rf"m={m:>2}: ours .* clarabel .* qoco .* ratio", text), text
    assert "infeasible instances of the scan" in text and "the warm run through" in text
    verdicts = _floor_verdicts(text)
    assert sorted(verdicts) == sorted(EXACT_FLOORS), text
    return verdicts


@pytest.mark.timeout(300)
def test_bench_exact_prints_its_table():
    _check_exact_output(_run("bench_exact.py", "--count", "5", "--repeats", "1").stdout)


@pytest.mark.timeout(300)
def test_bench_exact_strict_exits_1_exactly_when_a_floor_is_missed():
    out = _run("bench_exact.py", "--count", "5", "--repeats", "1", "--strict", check=False)
    verdicts = _check_exact_output(out.stdout)
    assert out.returncode == (0 if all(verdicts.values()) else 1), out.stdout + out.stderr


@pytest.mark.timeout(300)
def test_soak_core_finds_nothing_claimed_valid_that_is_not():
    text = _run("soak_core.py", "--seconds", "5").stdout
    # soak_core exits 1 when any of these is not zero; the lines must also be there.
    for line in (
        "invalid but claimed valid: 0",
        "auto not converged on feasible: 0",
        "iteration cap exceeded: 0",
        "exceptions: 0",
    ):
        assert line in text


@pytest.mark.timeout(300)
def test_analytic_exponent_prints_its_table():
    text = _run("analytic_exponent.py", "--count", "5").stdout
    for name in ("fuzzy", "analytic n=1", "analytic n=3", "analytic n=5"):
        assert sum(line.startswith(name + " ") for line in text.splitlines()) == 6, name
    # the seed's examples converge for every weighting
    assert text.count("72/72    100.0%") == 4 * 4


TELEOP_FLOORS = ("rate received over", "rate by stamps", "deadman release")


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_bench_teleop_prints_its_floors():
    """A short run (2 s window, 2 releases): every floor printed, the child stopped
    cleanly.  Not whether the floors were met: that is the machine's load."""
    pytest.importorskip("rclpy")
    pytest.importorskip("sensor_msgs.msg")
    out = _run("bench_teleop.py", "--duration", "2", "--releases", "2", "--strict", check=False)
    text = out.stdout
    verdicts = _floor_verdicts(text)
    for name in TELEOP_FLOORS:
        assert [k for k in verdicts if k.startswith(name)], f"floor '{name}' not printed\n{text}"
    assert "teleop exit code after SIGINT: 0" in text, text + out.stderr
    assert "missing 0" in text, text
    assert out.returncode == (0 if all(verdicts.values()) else 1), text + out.stderr


@pytest.mark.timeout(400)
def test_bench_lifecycle_prints_its_table_and_floor():
    pytest.importorskip("rclpy")
    text = _run("bench_lifecycle.py", "--cycles", "2", timeout=360).stdout
    assert "configure-to-active s | activate-to-first-answer ms" in text, text
    rows = [line for line in text.splitlines() if re.match(r"^\s+\d+ \|", line)]
    assert len(rows) == 2, text
    assert "process start with autostart until 'ready:'" in text, text
    assert [k for k in _floor_verdicts(text) if k.startswith("configure-to-active")], text


BENCH_MANY_FLOORS = (
    "solve_many m=4 one core",
    "solve_many m=4 two cores",
    "new grasp + exact solve, solve(Grasp())",
    "new grasp + exact solve >= 10x",
    "FLRS on a new grasp",
)


@pytest.mark.timeout(300)
def test_bench_many_prints_its_table_and_floors():
    text = _run("bench_many.py", "--quick").stdout
    assert "grasps/s" in text and "pairs/s" in text, text
    assert "solve_many, FLRS, m = 4" in text, text
    assert re.search(r"rows by difficulty, 2 workers +\| +[\d,]+ grasps/s \([\d.]+x", text), text
    assert re.search(r"Newton iterations, mean a grasp +\| +\d+\.\d\d$", text, re.M), text
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.split("|")]
        if len(cells) == 6 and cells[0].isdigit():
            rows[int(cells[0])] = NUMBER.findall("|".join(cells[1:]))
    assert sorted(rows) == list(range(3, 11)), text
    assert all(len(numbers) == 6 for numbers in rows.values()), rows
    verdicts = _floor_verdicts(text)
    for name in BENCH_MANY_FLOORS:
        assert any(key.startswith(name) for key in verdicts), (name, verdicts)


def test_bench_capacity_prints_its_table_and_floor():
    out = _run("bench_capacity.py", "--instances", "3")
    text = out.stdout
    assert "Clarabel/seen" in text and "kernel share" in text, text
    rows = [line for line in text.splitlines() if re.match(r"^\s*\d+ \|", line)]
    assert [int(r.split("|")[0]) for r in rows] == [3, 4, 6, 8], text
    assert all(r.strip().endswith("3/3") for r in rows), text  # every capacity agrees
    for grasp in ("seen", "new"):
        floor = (
            f"median wrench_capacity >= 5x faster than Clarabel direct at every m, {grasp} grasp"
        )
        assert floor in _floor_verdicts(text), text


def test_bench_model_prints_its_table_and_floors():
    out = _run("bench_model.py", "--count", "3", "--repeats", "1", timeout=600)
    text = out.stdout
    assert "optimal" in text and "clar raw" in text and "agree" in text, text
    rows = [line for line in text.splitlines() if re.match(r"^\s*\d+\s+3\s", line)]
    assert [int(r.split()[0]) for r in rows] == list(range(2, 11)), text
    verdicts = _floor_verdicts(text)
    for name in (
        "agreement with Clarabel",
        "W F = Q",
        "every cone",
        "every infeasible",
        "optimal median with the model",
        "optimal >= 5x faster",
    ):
        assert any(key.startswith(name) for key in verdicts), (name, verdicts)


@pytest.mark.timeout(300)
def test_bench_solver_prints_its_table():
    text = _run("bench_solver.py", "--rounds", "1").stdout
    rows = [
        line
        for line in text.splitlines()
        if line.count("|") == 4
        and line.split("|")[0].strip() in ("flrs", "auto", "optimal", "moving")
    ]
    assert len(rows) == 12, text
    assert sum(line.split("|")[0].strip() == "moving" for line in rows) == 3, text
    for line in rows:
        # solve() med/p99, Solver.solve med/p99, ratio
        assert len(NUMBER.findall(line.split("|", 2)[2])) == 5, line
    assert list(_floor_verdicts(text)) == ["Solver.solve median <= 1.05 x solve() at every row"]
    assert re.search(r"^moving  : Solver.update \+ solve .* \d+\.\d\d-\d+\.\d\d ", text, re.M)

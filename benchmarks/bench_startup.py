"""How long solver_node takes to start after each install path, first and second time.

For each path the kernel cache starts empty (``FLRS_CACHE_DIR`` = a new folder), as on a
machine that never ran this version:

* ``editable``: this checkout's ``solver_node`` (``pip install -e``, what dev.sh sets up),
  first without and then with ``python -m flrs_core.compile`` ahead of it;
* ``pip``: ``pip install --no-deps --prefix`` of this checkout (a copy at a new path);
  its first start compiles unless ``flrs-compile`` ran;
* ``colcon``: the README's ``colcon build`` in a copy of the checkout (its install step
  compiles the kernels), then ``install/lib/flrs_ros/solver_node``.

Start time = from spawning the process to its ``ready:`` log line (the node serves
topics and services from then on).  Discovery OFF, single process.  Prints one table.

    bash scripts/dev.sh run python benchmarks/bench_startup.py [--paths editable,pip,colcon]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "ros"))  # node_procs: the tests' process helpers

from node_procs import keep_dds_on_loopback  # noqa: E402


def start_time(command: list, env: dict, timeout: float = 900.0) -> tuple[float, str]:
    """Seconds from spawn to ``ready:``, and the log; the child is stopped by SIGINT."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines, took = [], float("nan")
    try:
        deadline = t0 + timeout
        while time.perf_counter() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "ready:" in line:
                took = time.perf_counter() - t0
                break
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=60)
        lines.append(rest)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return took, "".join(lines)


def compiled_count(log: str) -> str:
    for line in log.splitlines():
        if "kernels ready in" in line and "(" in line:
            return line.split("(", 1)[1].split(" compiled")[0]
    return "?"


def copy_checkout(dest: Path) -> None:
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    for rel in files:
        src = REPO / rel
        if src.is_file() and not rel.startswith((".venv", "log/", "results/")):
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", default="editable,pip,colcon")
    args = ap.parse_args(argv)
    keep_dds_on_loopback("flrs-bench-startup-")
    base = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="OFF", PYTHONUNBUFFERED="1")
    bindir = Path(sys.executable).parent
    rows = []
    with tempfile.TemporaryDirectory(prefix="flrs-startup-") as tmp:
        tmp = Path(tmp)
        for path in args.paths.split(","):
            env = dict(base, FLRS_CACHE_DIR=str(tmp / f"cache-{path}"))
            prep = ""
            if path == "editable":
                cmd = [str(bindir / "solver_node")]
                first, log1 = start_time(cmd, env)
                second, log2 = start_time(cmd, env)
                rows.append(
                    (path, "none", "", first, compiled_count(log1), second, compiled_count(log2))
                )
                env = dict(env, FLRS_CACHE_DIR=str(tmp / "cache-editable-2"))
                t0 = time.perf_counter()
                subprocess.run(
                    [sys.executable, "-m", "flrs_core.compile"],
                    env=env,
                    check=True,
                    capture_output=True,
                )
                prep = f"{time.perf_counter() - t0:.1f}"
                first, log1 = start_time(cmd, env)
                rows.append((path, "flrs-compile", prep, first, compiled_count(log1)))
            elif path == "pip":
                prefix = tmp / "pip-prefix"
                t0 = time.perf_counter()
                # --ignore-installed: a plain --prefix install would uninstall this
                # checkout's editable install of the same distribution first.
                subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "pip",
                        "install",
                        "--quiet",
                        "--no-deps",
                        "--ignore-installed",
                        "--prefix",
                        str(prefix),
                        str(REPO),
                    ],
                    env=env,
                    check=True,
                    capture_output=True,
                )
                prep = f"{time.perf_counter() - t0:.1f}"
                site = next(prefix.glob("lib/python*/site-packages"))
                env = dict(env, PYTHONPATH=str(site))
                cmd = [
                    sys.executable,
                    "-c",
                    "from flrs_ros.entry import solver_node; raise SystemExit(solver_node())",
                ]
                first, log1 = start_time(cmd, env)
                rows.append((path, "pip install", prep, first, compiled_count(log1)))
            elif path == "colcon":
                ws = tmp / "ws"
                copy_checkout(ws)
                env = dict(env, AMENT_PREFIX_PATH=sys.prefix)
                t0 = time.perf_counter()
                out = subprocess.run(
                    [
                        str(bindir / "colcon"),
                        "build",
                        "--merge-install",
                        "--base-paths",
                        ".",
                        "flrs_interfaces_py",
                    ],
                    cwd=ws,
                    env=env,
                    capture_output=True,
                    text=True,
                )
                if out.returncode != 0:
                    print(out.stdout[-3000:], out.stderr[-3000:])
                    return 1
                prep = f"{time.perf_counter() - t0:.1f}"
                cmd = [
                    "bash",
                    "-c",
                    f"source {ws}/install/setup.bash && exec {ws}/install/lib/flrs_ros/solver_node",
                ]
                first, log1 = start_time(cmd, env)
                rows.append((path, "colcon build", prep, first, compiled_count(log1)))
            else:
                print(f"unknown path {path!r}")
                return 2
            second, log2 = start_time(cmd, env)
            rows[-1] = rows[-1] + (second, compiled_count(log2))
    print(f"\nsolver_node start-up, kernel cache empty before each path; {cpu_note()}")
    print(
        "path     | set-up before first start | set-up s | first start s (compiled) | "
        "second start s (compiled)"
    )
    for path, prep_name, prep, first, c1, second, c2 in rows:
        print(
            f"{path:8} | {prep_name:25} | {prep:>8} | {first:13.1f} ({c1:>2}) | "
            f"{second:14.1f} ({c2:>2})"
        )
    print("floors: first start after a colcon build <= 30 s, second start <= 3 s")
    return 0


def cpu_note() -> str:
    try:
        from flrs_core.studies.common import cpu_model

        return (
            f"{cpu_model()}, {os.cpu_count()} logical cores, load average {os.getloadavg()[0]:.1f}"
        )
    except Exception:  # noqa: BLE001 - a note only
        return f"{os.cpu_count()} logical cores"


if __name__ == "__main__":
    raise SystemExit(main())

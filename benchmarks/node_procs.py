"""What the node benchmarks share: loopback-only DDS, the child environment, the node
command line and the shared-memory leak check.  Imported by bench_nodes.py and
soak_nodes.py (run as scripts, so this folder is on sys.path)."""

from __future__ import annotations

import os
import random
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def keep_dds_on_loopback(log_prefix: str) -> None:
    """Set before rclpy is imported: loopback discovery, a random domain, logs in /tmp."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(1, 100)))
    os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix=log_prefix))


def child_env() -> dict:
    """This process's environment with the checkout on PYTHONPATH and unbuffered output."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in
                                        env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def node_command(script: str, module: str) -> list:
    """The venv's console script, or ``python -m module`` when it is not installed."""
    exe = Path(sys.executable).parent / script
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", module]


def shm_in_use(name: str) -> bool:
    """Is /dev/shm/<name> still mapped by some process (i.e. not leaked)?"""
    target = f"/dev/shm/{name}"
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                if target in (proc / "maps").read_text():
                    return True
            except OSError:
                continue
    return False

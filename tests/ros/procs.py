"""Helpers for the tests that run the nodes as separate processes (loopback only).

One implementation serves the tests, the node benchmarks and the soak:
``benchmarks/node_procs.py`` (child processes stopped by their own PID, Fast DDS
shared-memory checks).  This module adds what only tests need: skip when the nodes
can be neither run as installed scripts nor imported.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from node_procs import (ChildProcess, fastdds_shm, installed_script, leaked_shm,  # noqa: E402,F401
                        memory_mb, own_shm, ros_args, shm_in_use)


def node_command(script: str, module: str) -> list:
    """The installed console script, or ``python -m module``; skip if neither can run."""
    exe = installed_script(script)
    if exe is not None:
        return [exe]
    if importlib.util.find_spec("flrs_ros") is None:
        pytest.skip(f"{script} is not installed and flrs_ros is not importable")
    return [sys.executable, "-m", module]

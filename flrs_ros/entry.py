"""Console entry points (``solver_node``, ``load_generator_node``, ``wrench_teleop_node``;
``ros2 run`` finds them).

Each one imports its node module first (numba, scipy and rclpy: one to a few seconds on a
busy machine) and then calls the module's ``main``.  A SIGINT or SIGTERM that arrives
while the imports load ends the process with exit code 0 and no traceback, as one that
arrives later does: :func:`flrs_ros.spin.on_stop_signal` is the Python-level handler of
both signals from the start (it raises ``KeyboardInterrupt`` until ROS starts, and a
``KeyboardInterrupt`` out of ``main`` is a stop too).
"""

from __future__ import annotations

import importlib

from .spin import install_stop_handlers

__all__ = ["load_generator_node", "solver_node", "wrench_teleop_node"]


def _run(module: str) -> int:
    install_stop_handlers()
    try:
        main = importlib.import_module(module).main
        # (main too: a signal between its kernels and rclpy.init raises there, outside
        # node_base.run's handling)
        return main()
    except KeyboardInterrupt:
        return 0


def solver_node() -> int:
    return _run("flrs_ros.solver_node")


def load_generator_node() -> int:
    return _run("flrs_ros.load_generator_node")


def wrench_teleop_node() -> int:
    return _run("flrs_ros.wrench_teleop_node")

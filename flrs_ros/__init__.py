"""flrs_ros: thin rclpy nodes around flrs_core.

* :mod:`flrs_ros.conversions` -- the one module that knows both ROS messages and
  flrs_core types (geometry -> Grasp, wrench -> array, SolveResult -> messages).
* :mod:`flrs_ros.solver_node` -- ``solver_node``: streams contact forces for the latest
  wrench command and serves ``solve``.
* :mod:`flrs_ros.load_generator_node` -- ``load_generator_node``: sends a wrench
  sequence, matches the answers and writes a CSV report.
* :mod:`flrs_ros.wrench_teleop_node` -- ``wrench_teleop_node``: a wrench from the
  keyboard or a joystick.
* :mod:`flrs_ros.node_base` -- what the nodes share: parameter tables, quiet publishers,
  guarded callbacks, the console ``run``.
* :mod:`flrs_ros.diagnostics` -- solver_node's diagnostics report from its state (no
  rclpy).
* :mod:`flrs_ros.params` -- parameter descriptors and the packaged YAML defaults.
* :mod:`flrs_ros.qos` -- the topics' quality-of-service profiles.

Importing this package does not import rclpy; the submodules do.
"""

__all__ = [
    "conversions",
    "diagnostics",
    "node_base",
    "params",
    "qos",
    "solver_node",
    "load_generator_node",
    "wrench_teleop_node",
]

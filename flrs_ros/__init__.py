"""flrs_ros: thin rclpy nodes around flrs_core.

* :mod:`flrs_ros.conversions` -- the one module that knows both ROS messages and
  flrs_core types (geometry -> Grasp, wrench -> array, SolveResult -> messages).
* :mod:`flrs_ros.solver_node` -- ``solver_node``: streams contact forces for the latest
  wrench command and serves ``solve``.
* :mod:`flrs_ros.load_generator_node` -- ``load_generator_node``: sends a wrench
  sequence, matches the answers and writes a CSV report.
* :mod:`flrs_ros.params` -- parameter descriptors and the packaged YAML defaults.
* :mod:`flrs_ros.qos` -- the topics' quality-of-service profiles.

Importing this package does not import rclpy; the submodules do.
"""

__all__ = ["conversions", "params", "qos", "solver_node", "load_generator_node"]

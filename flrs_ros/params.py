"""Parameter declaration helpers and the packaged YAML defaults of the nodes.

The nodes take their default parameter values from ``config/<node>.yaml``
(``<node_name>: ros__parameters:``), found relative to this package so that nothing
needs ``AMENT_PREFIX_PATH`` at run time.  Search order (first file that exists):

1. ``flrs_ros/config/<file>`` inside the package (package data),
2. ``<repo>/config/<file>`` next to the package (source checkout, editable install),
3. ``<sys.prefix>/share/flrs_ros/config/<file>`` (pip/setup.py ``data_files``),
4. the ament share directory of ``flrs_ros`` when the ament index is available.

Values given with ``--ros-args -p`` / ``--params-file`` or ``parameter_overrides``
override these defaults as usual.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

__all__ = [
    "find_config",
    "packaged_defaults",
    "describe",
    "float_range",
    "int_range",
]

PACKAGE = "flrs_ros"


def _candidates(filename: str):
    here = Path(__file__).resolve().parent
    yield here / "config" / filename
    yield here.parent / "config" / filename
    yield Path(sys.prefix) / "share" / PACKAGE / "config" / filename
    if os.environ.get("AMENT_PREFIX_PATH"):
        try:
            from ament_index_python.packages import get_package_share_directory

            yield Path(get_package_share_directory(PACKAGE)) / "config" / filename
        except Exception:  # noqa: BLE001 (not in the ament index: fine, it is optional)
            return


def find_config(filename: str) -> Path | None:
    """Path of a packaged config file, or None if none of the locations has it."""
    for path in _candidates(filename):
        if path.is_file():
            return path
    return None


def _flatten(prefix: str, value, out: dict) -> None:
    if isinstance(value, dict):
        for key, sub in value.items():
            _flatten(f"{prefix}.{key}" if prefix else str(key), sub, out)
    else:
        out[prefix] = value


def packaged_defaults(node_basename: str) -> dict:
    """Flat ``{"geometry.positions": [...], ...}`` from ``config/<node_basename>.yaml``.

    Reads the ``<node_basename>: ros__parameters:`` section; returns ``{}`` when the file
    is absent (the node then uses its built-in defaults).  A file that exists but cannot
    be read raises ``ValueError`` naming it.
    """
    path = find_config(f"{node_basename}.yaml")
    if path is None:
        return {}
    import yaml

    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh) or {}
        section = doc.get(node_basename, doc.get("/**", {})) or {}
        params = section.get("ros__parameters", {}) or {}
    except Exception as exc:
        raise ValueError(f"cannot read parameter defaults from {path}: {exc}") from exc
    out: dict = {}
    _flatten("", params, out)
    return out


def float_range(low: float, high: float, step: float = 0.0) -> list:
    """``floating_point_range`` for a ParameterDescriptor."""
    return [FloatingPointRange(from_value=float(low), to_value=float(high), step=float(step))]


def int_range(low: int, high: int, step: int = 1) -> list:
    """``integer_range`` for a ParameterDescriptor."""
    return [IntegerRange(from_value=int(low), to_value=int(high), step=int(step))]


def describe(
    description: str, *, read_only: bool = False, floating=None, integer=None, constraints: str = ""
) -> ParameterDescriptor:
    """A ParameterDescriptor with description, read_only flag and optional range."""
    d = ParameterDescriptor(
        description=description, read_only=read_only, additional_constraints=constraints
    )
    if floating is not None:
        d.floating_point_range = float_range(*floating)
    if integer is not None:
        d.integer_range = int_range(*integer)
    return d

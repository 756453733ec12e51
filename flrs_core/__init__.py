"""flrs_core: contact forces for a multi-fingered grasp (Hunter 1996, FLRS), no ROS inside.

>>> import flrs_core
>>> g = flrs_core.SEED_GRASPS[3]
>>> r = flrs_core.solve(g, [1.0, 0, 0, 0, 0, 0])
>>> r.converged
True
"""

from ._numba_cache import cache_dir as kernel_cache_dir
from ._numba_cache import kernel_counts
from .api import METHODS, solve, solve_batch, warmup
from .errors import FLRSInputError
from .grasp import (
    SEED_GRASPS,
    SEED_SPHERE_ANGLES,
    Grasp,
    contact_frame,
    cross_product_matrix,
    grasp_matrix,
    internal_force_directions,
    sphere_grasp,
    sphere_positions,
)
from .many import ManyResult, solve_many
from .model import support_function, wrench_capacity
from .result import SolveResult, Status, certify, friction_margin, wrench_residual
from .solver import Solver

__version__ = "0.1.0"

__all__ = [
    "FLRSInputError",
    "Grasp",
    "ManyResult",
    "SEED_GRASPS",
    "SEED_SPHERE_ANGLES",
    "SolveResult",
    "Solver",
    "Status",
    "METHODS",
    "certify",
    "contact_frame",
    "cross_product_matrix",
    "friction_margin",
    "grasp_matrix",
    "internal_force_directions",
    "kernel_cache_dir",
    "kernel_counts",
    "solve",
    "solve_batch",
    "solve_many",
    "sphere_grasp",
    "sphere_positions",
    "support_function",
    "warmup",
    "wrench_capacity",
    "wrench_residual",
    "__version__",
]

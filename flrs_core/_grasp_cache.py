"""The per-grasp cache: one dict in a Grasp's ``_cache`` slot, made on first use.

It holds what the solvers derive from a grasp and keep for its next solve - the FLRS
kernel inputs (``"flrs_inputs"``), the exact solver's tables and result pages
(``"exact_tables"``) and the Solvers :func:`flrs_core.solve` keeps per option set - and
dies with the grasp (``docs/design.md``, "One Solver object").
"""

from __future__ import annotations

from .errors import FLRSInputError


def grasp_cache(grasp) -> dict:
    """The cache dict of ``grasp`` (FLRSInputError naming ``grasp`` for a non-Grasp)."""
    try:
        cache = grasp._cache
    except AttributeError:
        raise FLRSInputError(
            "grasp", f"expected a flrs_core.Grasp, got {type(grasp).__name__}"
        ) from None
    if cache is None:
        cache = grasp._cache = {}
    return cache

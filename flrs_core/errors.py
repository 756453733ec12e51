"""Errors raised by flrs_core for bad input.

Every public function of :mod:`flrs_core` checks its arguments once, at the
boundary, and raises :class:`FLRSInputError` (a :class:`ValueError`) whose
message names the offending argument, what was received and what was expected.
A grasp that cannot hold a wrench is *not* an error: the solvers return a
:class:`~flrs_core.result.SolveResult` whose ``status`` says ``infeasible``.
"""

from __future__ import annotations

__all__ = ["FLRSInputError"]


class FLRSInputError(ValueError):
    """Bad input to a public flrs_core function.

    Attributes
    ----------
    argument : str
        Name of the offending argument (``"positions"``, ``"wrench"``, ...).
    """

    def __init__(self, argument: str, message: str):
        self.argument = argument
        super().__init__(f"{argument}: {message}")

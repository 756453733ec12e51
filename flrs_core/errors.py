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
    contact : int or None
        Index of the offending contact when the problem is one contact's (a zero normal,
        friction <= 0, a bound below another, ...), else None.
    """

    def __init__(self, argument: str, message: str, contact: int | None = None):
        self.argument = argument
        self.contact = contact
        self._message = message
        super().__init__(f"{argument}: {message}")

    def __reduce__(self):  # (pickled whole: a worker process's error reaches its caller)
        return type(self), (self.argument, self._message, self.contact)

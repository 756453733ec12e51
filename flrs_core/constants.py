"""Every tolerance and limit that more than one module uses: the one definition.

A leaf module (it imports nothing of the package): the compiled kernels read these
names as compile-time constants, and the kernel cache folder's hash covers this file
(:mod:`flrs_core._numba_cache`), so a changed value compiles afresh.  Why each value is
what it is: ``docs/design.md`` ("Numerics", "One Solver object").
"""

from __future__ import annotations

#: Largest magnitude accepted for a wrench component [N, N m], a contact coordinate, a
#: friction coefficient and every option that is a force the solvers add to the answer
#: (``cone_shift``, ``convergence_offset``, ``stability_offset`` [N]).  It keeps squared
#: norms and cross products (about LIMIT**2 * 1e30 at worst) finite.
MAGNITUDE_LIMIT = 1e50
#: Two contacts closer than COINCIDENT_TOLERANCE times the grasp's size are one contact
#: (:class:`flrs_core.Grasp` refuses them).
COINCIDENT_TOLERANCE = 1e-9
#: Largest memory [bytes] an option may ask for (``history=True`` keeps every iterate:
#: about ``8 (6 m + m^2)`` bytes per iteration for m contacts).
HISTORY_BYTES_LIMIT = 256 * 2**20

#: Certification (:func:`flrs_core.result.certify`, both kernels): ``||W F - Q||`` within
#: WRENCH_RTOL of ``max(||F||, ||Q''||, tiny)`` (not of ||Q|| alone: forces that squeeze
#: hard may leave a residual of 1e-9 of ||F||, more than 1e-9 of ||Q||) ...
WRENCH_RTOL = 1e-9
#: ... and every engaged contact's friction margin above -CONE_ATOL of that scale.
CONE_ATOL = 1e-9

#: A wrench lies outside the range of the engaged contacts' grasp matrix when its
#: component outside that range exceeds RANGE_RTOL of it, in the grasp's frame: one
#: range test for FLRS and the exact solver (its ``NULL_TOL``).
RANGE_RTOL = 1e-10
#: Relative singular value below which a wrench direction counts as unreachable.
RANK_RTOL = 1e-10

#: A Farkas certificate d is accepted when its polar-cone violation times the force
#: scale is at most CERTIFICATE_TOL times ``gamma`` (:func:`flrs_core.exact.certificate_quality`).
CERTIFICATE_TOL = 1e-9
#: Exact answers are shown optimal when the weak-duality gap is below this (relative).
OPTIMALITY_RTOL = 1e-8
#: Relative dual-gradient target ``||W F - Q|| <= tol max(||Q||, ||F||)`` of the exact kernel.
DEFAULT_TOL = 1e-12

#: FLRS rounding-noise floors (not in the seed): ``|w_ij| <= WEIGHT_NOISE`` counts as a
#: zero pair weight, and every er_dot counts as zero when ``max |er_dot| <= ER_DOT_NOISE
#: max ||er_i||``.
WEIGHT_NOISE = 1e-12
ER_DOT_NOISE = 1e-12

#: A Solver keeps its warm start across ``update(grasp)`` when the contacts (same count,
#: engagement pattern and bi-directional flags) moved by at most WARM_KEEP_MOVE of the
#: grasp's size and every normal turned by at most WARM_KEEP_ANGLE [rad].  Measured on
#: random grasps: moves of 1 % of the size take 3.8 Newton iterations warm against 7.4
#: cold, 10 % still 6.1 against 6.9; an unrelated grasp's dual takes more than a cold start.
WARM_KEEP_MOVE = 0.05
WARM_KEEP_ANGLE = 0.05

"""Studies of FLRS: the seed's chapter VII and appendix A figures, and beyond.

Run them with ``flrs-study all --out DIR`` (or ``python -m flrs_core.studies``); each
study writes PNG plots and the CSV data behind every plot into DIR and returns a short
text summary.  ``docs/studies.md`` maps every output to the seed's figures.

===================  ==================================================  ===========================
subcommand           what                                                seed
===================  ==================================================  ===========================
``planar``           72 planar wrenches, 3/4/5-contact spheres:          Figs 7.2-7.8, eqs 7.1-7.2
                     norm(F) and cost vs angle, RMS cost
``random``           72 random spatial wrenches, 5 contacts              Figs 7.9, 7.10
``offset``           convergence offset dX sweep, 3 contacts             Figs 7.11, 7.12
``friction``         mu = 0.4, 0.5, 0.6, 3 contacts                      Figs 7.13, 7.14
``two-contact``      two-contact convergence; per-contact cone pictures  Figs 6.2-6.4, ``a2_plot``
``transitions``      contacts 2, 4, 5 engaged in turn                    Figs A.1-A.6 (A.1.1)
``general``          random grasps m = 2..10, feasible and infeasible    (beyond the seed)
``peers``            time per solve vs other solvers, m = 3..10          (beyond the seed)
``offset-friction``  convergence offset dX against mu = 0.1..1.5         section 8.2 (open question)
``bounds``           FLRS with normal force bounds (ceilings, grips)     section 8.2 (beyond)
``capacity``         wrench capacity over the direction, with ceilings   section 8.2 (beyond)
``tuned``            seed vs tuned rule base on held-out grasps          section 8.2 (open question)
``tune``             the rule-base search (not part of ``all``)          section 8.2 (open question)
===================  ==================================================  ===========================

Modules: :mod:`.common` (wrench sets, timing, CSV, plotting), :mod:`.baselines`
(practical Nakamura by SLSQP, Yoshikawa-Nagai, QOCO and DAQP peers), :mod:`.planar`,
:mod:`.sensitivity`, :mod:`.convergence`, :mod:`.transitions`, :mod:`.general`,
:mod:`.peers`, :mod:`.offset_friction`, :mod:`.bounds`, :mod:`.capacity`, :mod:`.heldout`,
:mod:`.tune`, :mod:`.cli`.  Pure numpy/scipy/matplotlib (matplotlib imported lazily, Agg backend);
nothing here imports ROS.
"""

from .cli import STUDIES, main, run_study

__all__ = ["STUDIES", "main", "run_study"]

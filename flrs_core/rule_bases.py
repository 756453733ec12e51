"""Named FLRS rule-base presets and the friction law of ``convergence_offset="auto"``.

Presets (``solve(..., method="flrs", rule_base=NAME)``):

``"seed"``
    ``RB_ef`` of ``main_fnl`` with MATLAB's input centres and ``cfd_wt`` singletons
    (:data:`flrs_core.flrs.RULE_BASE`, Figure 4.4) - the default.
``"tuned"``
    The 7 x 7 rule base found by ``flrs-study tune`` (the evolutionary search the seed
    proposes in section 8.2), stored with its provenance - the command, the seed, the
    training set and its score - in ``flrs_core/data/rule_base_tuned.json``.  A preset
    may also carry input centres and output singletons; explicit ``input_centers`` /
    ``output_singletons`` options override them.  ``tests/core/test_rule_bases.py``
    regenerates the stored score.

``convergence_offset="auto"`` takes dX from the grasp's friction by the law fitted by
``flrs-study offset-friction`` (stored in the same data file, see
:func:`auto_convergence_offset`); with ``relative_offset=True`` the law gives dX as a
fraction of ``||Q||``.

Rationale and measurements: ``docs/studies.md`` ("Tuning").
"""

from __future__ import annotations

import json
import math
from functools import cache
from importlib import resources
from typing import NamedTuple

import numpy as np

from . import flrs as _flrs
from .errors import FLRSInputError

__all__ = [
    "PRESETS",
    "Preset",
    "preset",
    "preset_document",
    "symmetric_rule_base",
    "rule_base_genes",
    "OffsetLaw",
    "offset_law",
    "auto_convergence_offset",
    "effective_friction",
]

#: Names accepted by ``rule_base=``.
PRESETS = ("seed", "tuned")
_DATA_FILES = {"tuned": "rule_base_tuned.json"}
_OFFSET_FILE = "convergence_offset_law.json"


class Preset(NamedTuple):
    """A rule base with its fuzzy sets: ``rule_base`` (7, 7) ints 1..7 (row: set of
    ``er_dot_ij``, column: set of ``er_dot_ji``), ``input_centers`` (7,),
    ``output_singletons`` (7,), ``provenance`` (dict, empty for the seed's)."""

    name: str
    rule_base: np.ndarray
    input_centers: np.ndarray
    output_singletons: np.ndarray
    provenance: dict


def _frozen(a, dtype):
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


def _data(filename: str) -> dict:
    return json.loads(resources.files("flrs_core").joinpath("data", filename).read_text("utf-8"))


@cache
def preset_document(name: str) -> dict:
    """The JSON document of a stored preset (rule base, sets, provenance)."""
    if name not in _DATA_FILES:
        raise FLRSInputError(
            "rule_base", f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}"
        )
    return _data(_DATA_FILES[name])


@cache
def preset(name: str) -> Preset:
    """The preset ``name`` (one of :data:`PRESETS`), arrays read-only.

    >>> preset("seed").rule_base[0].tolist()
    [1, 1, 1, 2, 2, 3, 4]
    """
    if not isinstance(name, str) or name not in PRESETS:
        raise FLRSInputError(
            "rule_base", f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}"
        )
    if name == "seed":
        return Preset("seed", _flrs.RULE_BASE, _flrs.INPUT_CENTERS, _flrs.OUTPUT_SINGLETONS, {})
    doc = preset_document(name)
    rb = _frozen(doc["rule_base"], np.int64)
    if rb.shape != (7, 7) or rb.min() < 1 or rb.max() > 7:
        raise ValueError(f"corrupt preset file for {name!r}: rule_base {rb.tolist()}")
    centers = _frozen(doc.get("input_centers", _flrs.INPUT_CENTERS), np.float64)
    singletons = _frozen(doc.get("output_singletons", _flrs.OUTPUT_SINGLETONS), np.float64)
    return Preset(name, rb, centers, singletons, dict(doc.get("provenance", {})))


# --------------------------------------------------------------------------------------
# genome <-> rule base (the search's encoding, used by flrs_core.studies.tune)
# --------------------------------------------------------------------------------------
_UPPER = np.triu_indices(7)


def symmetric_rule_base(genes) -> np.ndarray:
    """(7, 7) symmetric rule base from its 28 upper-triangle entries (row-major, i <= j).

    FLRS computes one weight per unordered pair from ``(er_dot_ij, er_dot_ji)``; a
    symmetric base makes that weight independent of which contact is called i, i.e. of
    the contact order.  The seed's ``RB_ef`` is symmetric.
    """
    g = np.asarray(genes, dtype=np.int64)
    if g.shape != (28,):
        raise FLRSInputError("genes", f"expected 28 upper-triangle entries, got shape {g.shape}")
    rb = np.zeros((7, 7), dtype=np.int64)
    rb[_UPPER] = g
    rb.T[_UPPER] = g
    return rb


def rule_base_genes(rule_base) -> np.ndarray:
    """The 28 upper-triangle entries of a (7, 7) rule base.

    The inverse of :func:`symmetric_rule_base`."""
    return np.asarray(rule_base, dtype=np.int64)[_UPPER].copy()


# --------------------------------------------------------------------------------------
# convergence offset against friction
# --------------------------------------------------------------------------------------
class OffsetLaw(NamedTuple):
    """``dX(mu) = clip(a mu^b, low, high)``; absolute [N] or, ``relative``, a fraction of ||Q||."""

    a: float
    b: float
    low: float
    high: float

    def __call__(self, mu: float) -> float:
        return min(max(self.a * mu**self.b, self.low), self.high)


@cache
def _offset_laws() -> dict:
    doc = _data(_OFFSET_FILE)
    return {
        (rb, rel): OffsetLaw(*(float(law[k]) for k in ("a", "b", "low", "high")))
        for rb, laws in doc["laws"].items()
        for rel, law in (("absolute", laws["absolute"]), ("relative", laws["relative"]))
    }


def offset_law(rule_base: str = "seed", relative: bool = False) -> OffsetLaw:
    """The fitted law dX(mu) for a preset (``flrs-study offset-friction``)."""
    laws = _offset_laws()
    key = (rule_base, "relative" if relative else "absolute")
    if key not in laws:
        raise FLRSInputError(
            "convergence_offset",
            f"no 'auto' law for rule base {rule_base!r}; laws exist for "
            f"{sorted({k[0] for k in laws})}",
        )
    return laws[key]


def effective_friction(grasp) -> float:
    """The friction the law is evaluated at: the mean over engaged, unidirectional contacts
    (1.0 if there are none).  Measured against the minimum in docs/studies.md."""
    mu = np.asarray(grasp.friction, dtype=float)
    on = (np.asarray(grasp.engagement) > 0.0) & ~np.asarray(grasp.bidirectional, dtype=bool)
    return float(mu[on].mean()) if on.any() else 1.0


def auto_convergence_offset(grasp, rule_base="seed", relative: bool = False) -> float:
    """dX for ``convergence_offset="auto"``: the fitted law at :func:`effective_friction`.

    Parameters
    ----------
    grasp : Grasp.  rule_base : a preset name (a custom array uses the seed's law).
    relative : the law for ``relative_offset=True`` (dX as a fraction of ||Q||).

    Returns
    -------
    float, dX [N] (or [-] relative to ||Q||).
    """
    name = rule_base if isinstance(rule_base, str) else "seed"
    mu = effective_friction(grasp)
    dx = offset_law(name, relative)(mu)
    if not (math.isfinite(dx) and dx >= 0.0):  # pragma: no cover - guarded by the clip
        raise FLRSInputError("convergence_offset", f"the 'auto' law gave {dx} at mu = {mu}")
    return dx

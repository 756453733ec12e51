"""Input checking shared by the public boundary of flrs_core (never used in hot loops)."""

from __future__ import annotations

import numbers

import numpy as np

from .constants import HISTORY_BYTES_LIMIT as HISTORY_BYTES_LIMIT  # (re-exported)
from .constants import MAGNITUDE_LIMIT
from .errors import FLRSInputError


def _describe(value) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def real_array(value, name: str, *, shape=None, ndim=None, limit=None, finite=True) -> np.ndarray:
    """Return ``value`` as a finite float64 array, or raise FLRSInputError naming ``name``.

    ``shape`` may contain ``None`` for a free dimension.  Booleans, complex numbers,
    strings and objects are refused rather than silently converted.  With ``limit``,
    values of magnitude above it are refused too.  ``finite=False`` lets NaN and inf
    through (for :func:`flrs_core.certify`, which reports them as invalid forces).
    """
    if isinstance(value, (str, bytes)):
        raise FLRSInputError(
            name, f"expected an array of real numbers, got the string {_describe(value)}"
        )
    refuse_masked(value, name)
    try:
        arr = np.asarray(value)
    except Exception as exc:  # noqa: BLE001 (ragged lists and the like)
        raise FLRSInputError(
            name, f"could not be read as an array of real numbers ({exc})"
        ) from None
    if arr.dtype == object:
        raise FLRSInputError(name, f"expected an array of real numbers, got {_describe(value)}")
    if arr.dtype.kind == "b":
        raise FLRSInputError(name, "expected real numbers, got booleans")
    if arr.dtype.kind not in "iuf":
        raise FLRSInputError(name, f"expected real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=True)
    if ndim is not None and arr.ndim != ndim:
        raise FLRSInputError(name, f"expected a {ndim}-D array, got shape {arr.shape}")
    if shape is not None:
        if arr.ndim != len(shape) or any(
            s is not None and s != a for s, a in zip(shape, arr.shape)
        ):
            want = (
                "("
                + ", ".join("n" if s is None else str(s) for s in shape)
                + ("," if len(shape) == 1 else "")
                + ")"
            )
            raise FLRSInputError(name, f"expected shape {want}, got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))
        raise FLRSInputError(
            name, f"must be finite; non-finite value at index {tuple(int(b) for b in bad[0])}"
        )
    if limit is not None:
        check_limit(arr, name, limit)
    return arr


def refuse_masked(value, name: str) -> None:
    """Raise FLRSInputError if ``value`` is a masked array with masked entries: their
    hidden values would be used, so every argument of flrs_core refuses them."""
    if isinstance(value, np.ma.MaskedArray) and np.ma.is_masked(value):
        raise FLRSInputError(
            name,
            "is a masked array with masked entries; pass the values to use "
            "(for example value.filled(...))",
        )


def check_limit(arr: np.ndarray, name: str, limit: float = MAGNITUDE_LIMIT) -> None:
    """Raise FLRSInputError unless every ``|arr| <= limit`` (arr finite float64)."""
    if arr.size and float(np.max(np.abs(arr))) > limit:
        i = tuple(int(b) for b in np.unravel_index(int(np.argmax(np.abs(arr))), arr.shape))
        raise FLRSInputError(
            name,
            f"magnitude {float(np.abs(arr[i]))!r} at index {i} exceeds the "
            f"supported {limit:g} (squared norms would overflow)",
        )


def real_scalar(
    value, name: str, *, low=None, high=None, low_inclusive=True, high_inclusive=True
) -> float:
    """Return ``value`` as a finite float within the given bounds, or raise."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise FLRSInputError(name, f"expected a real number, got {_describe(value)}")
    x = float(value)
    if not np.isfinite(x):
        raise FLRSInputError(name, f"must be finite, got {x}")
    if low is not None and (x < low or (x == low and not low_inclusive)):
        raise FLRSInputError(name, f"must be {'>=' if low_inclusive else '>'} {low}, got {x}")
    if high is not None and (x > high or (x == high and not high_inclusive)):
        raise FLRSInputError(name, f"must be {'<=' if high_inclusive else '<'} {high}, got {x}")
    return x


def integer(value, name: str, *, low=None, high=None) -> int:
    """Return ``value`` as an int within bounds (bools refused), or raise."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Integral, np.integer)):
        raise FLRSInputError(name, f"expected an integer, got {_describe(value)}")
    x = int(value)
    if low is not None and x < low:
        raise FLRSInputError(name, f"must be >= {low}, got {x}")
    if high is not None and x > high:
        raise FLRSInputError(name, f"must be <= {high}, got {x}")
    return x


def boolean(value, name: str) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise FLRSInputError(name, f"expected True or False, got {_describe(value)}")

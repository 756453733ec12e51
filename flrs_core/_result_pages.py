"""The exact solver's compiled entry points and the result pages they write.

:func:`dual_newton` (one wrench; returns the function compiled for a single signature)
writes each solve into the next free slot of the model's page (:func:`paged`), which
the caller hands out as read-only views (``flrs_core.exact._Page``), so a solve allocates
nothing; :func:`dual_newton_batch` solves k wrenches into output arrays.  Both are thin
loops over the same :func:`flrs_core._dual_kernel._solve_one` on the same scratch, so a
batch row is bit for bit the single call.  The entries read the model through a view
without a reference count (:func:`_borrowed`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, njit
from numba import types as nb_types
from numba.extending import intrinsic

from . import _numba_cache  # noqa: F401  (its cache locator, before the first @njit)
from ._dual_kernel import _solve_one
from ._model_layout import (
    BAD_PAGE,
    CODE_FAILED,
    CODE_NOT_CONVERGED,
    NO_SLOT,
    O_M,
    PAGE_HEADER,
    R_CERT,
    R_L,
    R_Q,
    SLOT_EXTRA,
    _page_layout,
    _work,
    model_size,
)

__all__ = [
    "dual_newton",
    "dual_newton_unchecked",
    "dual_newton_batch",
    "paged",
    "page_slots",
    "next_page_slots",
    "FIRST_PAGE_SLOTS",
]


@intrinsic
def _f64_pointer(typingctx, address):
    """``(float64 *) address``."""
    sig = nb_types.CPointer(nb_types.float64)(nb_types.intp)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


@njit(cache=True, error_model="numpy", inline="always")
def _borrowed(model):
    """``model`` (1-d, C-contiguous) as an array without a reference count.

    Every array passed to a compiled helper is reference counted with atomic
    instructions on entry and exit, about 170 ns per warm-started solve at m = 10; the
    views of a borrowed array (the scratch S, the result slot) have no count, so the
    helpers skip that.  Valid only while the caller holds ``model`` - the entry points
    do, it is their argument - and never returned or stored.  (A non-contiguous array
    is returned as it is.)
    """
    if not model.flags.c_contiguous:
        return model
    return carray(_f64_pointer(model.ctypes.data), model.shape[0])


@njit(cache=True, error_model="numpy", inline="always")
def _start(model, S, Q, l0):
    """Copy ``Q`` and the start ``l0`` to ``S``; returns ``warm`` (False for an empty ``l0``).

    A wrench or start of the wrong length is written as NaN (CODE_BAD_INPUT).
    """
    ok = Q.shape[0] == 6
    warm = l0.shape[0] != 0
    okl = l0.shape[0] == 6 or not warm
    for k in range(6):
        S[R_Q, k] = Q[k] if ok else math.nan
        S[R_L, k] = (l0[k] if warm else 0.0) if okl else math.nan
    return warm


def _dual_newton(model, Q, l0, shift, max_iter, tol):
    """One exact solve for the wrench ``Q`` (6,) into the next free result slot of a paged
    model (:func:`paged`); returns ``(code, iterations, residual, slot)``.

    Parameters
    ----------
    model : paged per-grasp inputs, scratch and result slots, :func:`paged`.
    Q : (6,) wrench (force [N], moment [N m]) at the object origin.
    l0 : (6,) warm-start dual, or an empty array for a cold start.
    shift : float [N], cone apex shift ``c``; contact i uses ``c s_i``.
    max_iter : int, Newton iterations; tol : relative ``||W F - Q||`` target.

    Outputs (written to slot ``slot``, at the offsets of
    :func:`flrs_core._model_layout._page_layout`): ``F`` (m, 3) [N],
    ``margins`` (m,) [N], ``dual`` (6,), the unit certificate (6,) (zeros unless
    infeasible) and the torques ``tau`` (m,) [N m] of soft contacts (0 for the others).
    ``CODE_BAD_INPUT``: Q or the warm start is not finite or not of length
    6, or a component of Q exceeds the model's wrench limit.  ``slot`` is ``NO_SLOT`` (and nothing
    is solved) when every slot of the page is taken, ``BAD_PAGE`` when the model's length does not
    match its page header.  The slot is claimed here, while the kernel holds the GIL, so that no two
    calls, from any threads, ever write to the same one.
    """
    model = _borrowed(model)
    n = model.shape[0]
    m = int(model[O_M]) if n > O_M else 0
    o = _page_layout(m, 0)[0]
    if not (m >= 1 and o + PAGE_HEADER <= n):
        return CODE_FAILED, 0, math.nan, BAD_PAGE
    k = int(model[o])
    n_slots = int(model[o + 1])
    o, of, om, od, oc, ot, total = _page_layout(m, n_slots)
    if n != total or k < 0:
        return CODE_FAILED, 0, math.nan, BAD_PAGE
    if k >= n_slots:
        return CODE_NOT_CONVERGED, 0, math.nan, NO_SLOT
    model[o] = k + 1
    of += 3 * m * k
    om += m * k
    od += 6 * k
    oc += 6 * k
    ot += m * k
    F = model[of : of + 3 * m].reshape((m, 3))
    margins = model[om : om + m]
    dual = model[od : od + 6]
    T = model[ot : ot + m]
    S = _work(model)
    warm = _start(model, S, Q, l0)
    code, it, res = _solve_one(model, shift, warm, max_iter, tol, F, T, margins, dual, S, True)
    for a in range(6):
        model[oc + a] = S[R_CERT, a]
    return code, it, res, k


def _signature():
    """The one signature of :func:`dual_newton`.  Inputs of any layout, read-only or not,
    convert to it, so that no call compiles another version; a wrong dtype or ndim
    raises TypeError at once (the caller then checks the input)."""
    f1 = nb_types.Array(nb_types.float64, 1, "C")
    anyf1 = nb_types.Array(nb_types.float64, 1, "A", readonly=True)
    ret = nb_types.Tuple((nb_types.int64, nb_types.int64, nb_types.float64, nb_types.int64))
    return ret(f1, anyf1, anyf1, nb_types.float64, nb_types.int64, nb_types.float64)


_COMPILED = []


def dual_newton():
    """:func:`_dual_newton` compiled for :func:`_signature` (or loaded from numba's disk
    cache) on the first call of this function, which returns it."""
    if not _COMPILED:
        _COMPILED.append(njit(_signature(), cache=True, error_model="numpy")(_dual_newton))
    return _COMPILED[0]


def dual_newton_unchecked():
    """The compiled entry of :func:`dual_newton` itself, without numba's type dispatch
    (about 150 ns less per call: the dispatcher types every argument before it finds the
    one signature).  Unchecked, and a memory hazard otherwise: the caller must pass
    exactly :func:`_signature`'s types - a C-contiguous float64 model, float64 1-d ``Q``
    and ``l0`` (native byte order, any strides), a float, an int and a float - because
    the entry only compares an array's item size: an int64 array is read as float64
    bits, and an array of another ndim is accepted with its own shape and strides.
    :func:`flrs_core.exact.solve_optimal` calls it only after identity tests on the dtype and ndim,
    and the dispatcher otherwise.
    """
    d = dual_newton()
    try:  # (numba's compile result of the one signature; not a documented interface)
        (cres,) = d.overloads.values()
        return cres.entry_point
    except (AttributeError, ValueError):  # pragma: no cover - another numba: the dispatcher
        return d


#: Slots of a grasp's first page; each renewal doubles them up to :func:`page_slots`.
FIRST_PAGE_SLOTS = 16


def page_slots(m):
    """Most result slots per page for ``m`` contacts: about 64 KB of results, at least 16."""
    return max(16, 8192 // (5 * m + SLOT_EXTRA))


def next_page_slots(model):
    """Slots of the page that replaces the (paged) ``model``'s: twice as many, at most
    :func:`page_slots` - a grasp solved a few times keeps a small page, a control loop's
    grows to the largest in a few renewals."""
    m = int(model[O_M])
    return min(2 * int(model[model_size(m) + 1]), page_slots(m))


def paged(model, n_slots):
    """A copy of the packed ``model`` (with or without a page) followed by a fresh page of
    ``n_slots`` result slots, each ``F`` (m, 3), ``margins`` (m,), ``dual`` (6,),
    ``certificate`` (6,) and ``torques`` (m,) (zeros: only soft contacts write theirs).

    The single-wrench entry :func:`dual_newton` writes each solve into the next free slot,
    so that the caller can hand out views of it as results (no allocation per solve);
    a full page is replaced by a new one (:func:`paged` of the old).  The scratch, with
    the last solve's reuse record, is copied as it is: no kernel writes to a full page.
    """
    m = int(model[O_M])
    head, *_, ot, length = _page_layout(m, n_slots)
    out = np.empty(length)
    out[:head] = model[:head]
    out[head] = 0.0
    out[head + 1] = n_slots
    out[ot:] = 0.0
    return out


@njit(cache=True, error_model="numpy")
def dual_newton_batch(model, Q, l0, shift, max_iter, tol, F, margins, duals, certs, info, T):
    """:func:`_dual_newton` for ``k`` wrenches ``Q`` (k, 6), each from the same start ``l0``
    (empty: cold).

    Outputs ``F`` (k, m, 3), ``margins`` (k, m), ``duals`` (k, 6), ``certs`` (k, 6),
    ``info`` (k, 3) = (code, iterations, residual), ``T`` (k, m) torques [N m] (zeros
    in: only soft contacts write theirs); row j is exactly what
    :func:`dual_newton` returns for ``Q[j]`` when called k times in a row on the same
    model: same code path, and the same reuse of the previous solve's evaluation
    (:func:`_solve_one`), through the model's scratch, which the two entries share.
    """
    model = _borrowed(model)
    S = _work(model)
    for j in range(Q.shape[0]):
        warm = _start(model, S, Q[j], l0)
        code, it, res = _solve_one(
            model, shift, warm, max_iter, tol, F[j], T[j], margins[j], duals[j], S, True
        )
        for a in range(6):
            certs[j, a] = S[R_CERT, a]
        info[j, 0] = code
        info[j, 1] = it
        info[j, 2] = res

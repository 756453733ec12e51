"""Conversions between ROS messages and flrs_core types.

This is the only module of the project that knows both worlds: the nodes never build a
:class:`flrs_core.Grasp` or read a :class:`flrs_core.SolveResult` field by field
themselves, and flrs_core never sees a message.

Data flow::

    ContactGeometry --geometry_to_grasp--> ContactGrasp (a Grasp) --.
    WrenchStamped  --wrench_to_array----> (6,) --------------------+--> flrs_core.solve
    SolveResult    --result_to_forces----> ContactForces              --> SolveResult

Every conversion of an incoming message checks it and raises :class:`ConversionError`
(a ``ValueError``) whose message names the offending field, what was received and what
was expected.  Frames are not transformed here (no tf2): callers compare frame ids.
"""

from __future__ import annotations

import math
from array import array

import numpy as np
from builtin_interfaces.msg import Time
from flrs_interfaces.msg import Contact, ContactForces, ContactGeometry
from geometry_msgs.msg import Point, Vector3, Wrench
from std_msgs.msg import Header

import flrs_core
from flrs_core.constants import MAGNITUDE_LIMIT

__all__ = [
    "ConversionError",
    "ContactGrasp",
    "capacity_value",
    "wrench_capacity",
    "STATUS_CODES",
    "status_code",
    "status_name",
    "geometry_to_grasp",
    "grasp_to_geometry",
    "geometry_from_lists",
    "wrench_to_array",
    "array_to_wrench",
    "result_to_forces",
    "fill_forces",
    "status_forces",
    "forces_to_array",
    "time_to_ns",
    "ns_to_time",
    "set_time",
    "WRENCH_LIMIT",
    "SUBNORMAL_BELOW",
    "FLOAT_MAX",
    "POSITION_LIMIT",
    "MODEL_LIMIT",
    "NO_CEILING",
]

#: Largest wrench component magnitude flrs_core.solve accepts (its documented limit,
#: 1e50, keeps every squared norm finite); larger values are rejected here, at the
#: boundary, like NaN.
WRENCH_LIMIT = MAGNITUDE_LIMIT

#: Smallest normal float64.  A nonzero number below it in magnitude (a subnormal) in an
#: incoming message is almost always a Python int assigned to a float64 field by a
#: sender whose rclpy does not check fields: the Kilted wheels then serialize the int's
#: bits, so 1 arrives as 5e-324.  Such values are rejected with that explanation.
SUBNORMAL_BELOW = 2.2250738585072014e-308
#: What a message carries instead of +inf (friction_margin of a bi-directional contact,
#: an unbounded residual): messages never hold NaN or inf.
FLOAT_MAX = 1.7976931348623157e308

_INT_TRAP = (
    "is subnormal (a Python int assigned to a float64 field arrives like this "
    "from rclpy without field checks: assign floats, e.g. 1.0 not 1)"
)

#: Largest contact coordinate magnitude [m] a geometry may have.  Far beyond any hand, and
#: inside the range where flrs_core's answers are certified to 1e-9 (see the README's
#: limits); a geometry beyond it is refused as invalid input, naming this limit.
POSITION_LIMIT = 1e6

#: Largest normal force bound [N] and torsional friction [m] a contact may have (the
#: core's limit on such numbers, 1e50); beyond it a geometry is refused, naming this.
MODEL_LIMIT = 1e50

#: How a message or a parameter writes "no ceiling" in ``max_normal_force``: 0 (the
#: field's default), because YAML, ROS parameters and many tools cannot write an
#: infinity.  +inf is accepted as well and means the same; flrs_core's Grasp holds inf.
NO_CEILING = 0.0

#: flrs_core.Status -> ContactForces.STATUS_* constant.  A numerical failure of the
#: solver (``FAILED``) is reported as ``STATUS_SOLVER_ERROR``.
STATUS_CODES = {
    flrs_core.Status.CONVERGED: ContactForces.STATUS_CONVERGED,
    flrs_core.Status.NOT_CONVERGED: ContactForces.STATUS_NOT_CONVERGED,
    flrs_core.Status.INFEASIBLE: ContactForces.STATUS_INFEASIBLE,
    flrs_core.Status.FAILED: ContactForces.STATUS_SOLVER_ERROR,
}

_STATUS_NAMES = {
    ContactForces.STATUS_UNSET: "unset",
    ContactForces.STATUS_CONVERGED: "converged",
    ContactForces.STATUS_NOT_CONVERGED: "not_converged",
    ContactForces.STATUS_INFEASIBLE: "infeasible",
    ContactForces.STATUS_INVALID_INPUT: "invalid_input",
    ContactForces.STATUS_NO_GEOMETRY: "no_geometry",
    ContactForces.STATUS_NO_COMMAND: "no_command",
    ContactForces.STATUS_STALE_COMMAND: "stale_command",
    ContactForces.STATUS_SOLVER_ERROR: "solver_error",
}


class ConversionError(ValueError):
    """A message that cannot be converted (NaN, wrong sizes, bad contact, ...).

    Attributes
    ----------
    field : str
        The offending field, e.g. ``"wrench.force"`` or ``"geometry.normals"``.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        self._message = message
        super().__init__(f"{field}: {message}")

    def __reduce__(self):
        return type(self), (self.field, self._message)


class ContactGrasp(flrs_core.Grasp):
    """A :class:`flrs_core.Grasp` built from a ContactGeometry message, which also keeps
    what the message says beyond the mechanics.

    Attributes
    ----------
    names : tuple of str
        ``Contact.name`` per contact ("" = unnamed), in the contacts' order.
    stamp_ns : int
        The geometry's ``header.stamp`` [ns], or the ``received_ns`` given to
        :func:`geometry_to_grasp` when that stamp is zero; ContactForces carries it as
        ``geometry_stamp``.

    Everything else is the Grasp's, and the solvers take it as one.  ``with_engagement``
    and pickling give a plain Grasp (without names and stamp).
    """

    __slots__ = ("names", "stamp_ns")

    def __init__(self, positions, normals, friction=0.4, *, names=(), stamp_ns=0, **model):
        super().__init__(positions, normals, friction, **model)
        self.names = tuple(names) if names else ("",) * self.m
        self.stamp_ns = int(stamp_ns)


def wrench_capacity(grasp: flrs_core.Grasp, wrench, result=None, *, cone_shift=0.0) -> float:
    """The grasp's capacity along ``wrench``: the largest t >= 0 such that t Q can be
    held with admissible forces (+inf when nothing bounds it, -inf when not even t = 0
    can), with the cones moved in by ``cone_shift`` [N].  ``result.capacity`` when the
    solve that gave ``result`` computed it (not NaN), else
    :func:`flrs_core.wrench_capacity`.  Raises what flrs_core raises."""
    known = getattr(result, "capacity", math.nan)
    if known is not None and not math.isnan(known):
        return float(known)
    return float(flrs_core.wrench_capacity(grasp, wrench, cone_shift=cone_shift))


def capacity_value(capacity) -> float:
    """ContactForces.capacity for a capacity from flrs_core (None: not computed).

    None or NaN -> ``CAPACITY_NOT_COMPUTED`` (-1); +inf (nothing bounds the wrench) ->
    :data:`FLOAT_MAX`; -inf (not even the zero multiple can be held) -> ``-FLOAT_MAX``:
    messages never hold inf.  Any other negative number (none is a capacity) -> -1.
    """
    if capacity is None:
        return ContactForces.CAPACITY_NOT_COMPUTED
    c = float(capacity)
    if c == -math.inf:
        return -FLOAT_MAX
    if not c >= 0.0:
        return ContactForces.CAPACITY_NOT_COMPUTED
    return min(c, FLOAT_MAX)


def status_code(status) -> int:
    """ContactForces.STATUS_* for a :class:`flrs_core.Status` (or its string value)."""
    try:
        return STATUS_CODES[flrs_core.Status(status)]
    except (ValueError, KeyError):
        return ContactForces.STATUS_SOLVER_ERROR


def status_name(code: int) -> str:
    """Lower-case name of a ContactForces.STATUS_* constant ("converged", ...)."""
    return _STATUS_NAMES.get(int(code), f"unknown({int(code)})")


def time_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int) -> Time:
    """Integer nanoseconds -> builtin_interfaces/Time."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def set_time(stamp: Time, ns: int) -> Time:
    """Write integer nanoseconds into an existing builtin_interfaces/Time; returns it.

    Cheaper than building a new Time in a 1 kHz loop.
    """
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
    return stamp


# --------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------


def geometry_to_grasp(
    msg: ContactGeometry, *, max_contacts: int | None = None, received_ns: int | None = None
) -> ContactGrasp:
    """Check a ContactGeometry message and build the :class:`flrs_core.Grasp`.

    Parameters
    ----------
    msg : flrs_interfaces/ContactGeometry, contacts in the frame ``msg.header.frame_id``.
    max_contacts : int, optional
        Refuse geometries with more contacts (checked before any array is built).
    received_ns : int, optional
        The geometry's stamp [ns] when its ``header.stamp`` is zero (the node passes
        the instant it took the geometry); default 0.

    Returns
    -------
    ContactGrasp
        The Grasp, with the contacts' names and the geometry's stamp.  Normal force
        bounds and torsional friction (Contact.msg) are passed to the Grasp only when a
        contact has them (``max_normal_force`` 0 or +inf = no ceiling): a geometry
        without them is today's model, built as before.

    Raises
    ------
    ConversionError
        Empty or too many contacts, non-finite numbers, a coordinate beyond
        :data:`POSITION_LIMIT` (1e6 m), zero normals, friction <= 0, engagement outside
        [0, 1], coincident contacts, two contacts with the same non-empty name, a
        negative force bound or torsional friction, a bound or torsional friction
        beyond :data:`MODEL_LIMIT`, ``max_normal_force`` below ``min_normal_force``, a
        minimum or a torsional friction on a bidirectional contact.  The field names
        the contact (``geometry.contacts[2].max_normal_force``), and the message its
        name when it has one.
    """
    contacts = msg.contacts
    m = len(contacts)
    if m == 0:
        raise ConversionError("geometry.contacts", "is empty; expected at least 2 contacts")
    if max_contacts is not None and m > max_contacts:
        raise ConversionError(
            "geometry.contacts", f"has {m} contacts, more than max_contacts={max_contacts}"
        )
    rows, names, flags = _contact_rows(contacts)
    table = np.array(rows, dtype=np.float64)
    plain = _plain_numbers(rows)
    if plain is None:  # some number fails (or may fail) a check: the checks name it
        _check_numbers(table, names)
    bidirectional = np.array(flags, dtype=bool)
    _check_names(names)
    if plain is None:
        _check_model(table, names)
    model = _contact_model(table) if plain is None or any(plain) else {}
    stamp = time_to_ns(msg.header.stamp)
    if stamp == 0 and received_ns is not None:
        stamp = int(received_ns)
    try:
        return ContactGrasp(
            table[:, _POSITION],
            table[:, _NORMAL],
            table[:, _FRICTION],
            engagement=table[:, _ENGAGEMENT],
            bidirectional=bidirectional,
            names=names,
            stamp_ns=stamp,
            **model,
        )
    except flrs_core.FLRSInputError as exc:
        raise _geometry_error(exc, names) from None


#: The Contact.msg field of each per-contact argument of flrs_core.Grasp.
_CONTACT_FIELDS = {"positions": "position", "normals": "normal"}


def _geometry_error(exc: flrs_core.FLRSInputError, names) -> ConversionError:
    """The ConversionError of a Grasp's refusal: about one contact, the field names it
    (``geometry.contacts[2].min_normal_force``) and the message its name, if it has one."""
    text = str(exc).split(": ", 1)[-1]
    i = exc.contact
    if i is None:
        return ConversionError(f"geometry.{exc.argument}", text)
    if names[i]:
        text = text.replace(f"contact {i}", f"contact {i} ('{names[i]}')", 1)
    field = _CONTACT_FIELDS.get(exc.argument, exc.argument)
    return ConversionError(f"geometry.contacts[{i}].{field}", text)


def _named(names, i: int) -> str:
    """The start of an error message about contact ``i``: its name, if it has one."""
    return f"contact '{names[i]}': " if names[i] else ""


def _check_names(names) -> None:
    """Non-empty names are unique (ContactForces.names must say which contact is which)."""
    seen: dict = {}
    for i, name in enumerate(names):
        if not name:
            continue
        if name in seen:
            raise ConversionError(
                f"geometry.contacts[{i}].name",
                f"'{name}' is also the name of contact {seen[name]}; names must be unique "
                "(or empty)",
            )
        seen[name] = i


#: The columns of :func:`_contact_rows`, and the numeric fields of Contact.msg in the
#: order :func:`geometry_to_grasp` checks them.
_POSITION, _NORMAL, _FRICTION, _ENGAGEMENT = slice(0, 3), slice(3, 6), 6, 7
_LO, _HI, _GAMMA = 8, 9, 10
_FIELDS = (
    ("position", slice(0, 3)),
    ("normal", slice(3, 6)),
    ("friction", slice(6, 7)),
    ("engagement", slice(7, 8)),
    ("min_normal_force", slice(8, 9)),
    ("max_normal_force", slice(9, 10)),
    ("torsional_friction", slice(10, 11)),
)
_MODEL_FIELDS = _FIELDS[4:]


def _contact_rows(contacts) -> tuple[list, tuple, list]:
    """The contact table's rows, the contacts' names and their bidirectional flags, read
    in one pass over the messages (each field of an rclpy message is a Python property:
    the position and normal are read once each).  A row is 11 floats: position (3) [m],
    normal (3), friction, engagement, min_normal_force [N], max_normal_force [N],
    torsional_friction [m]; the table is their (m, 11) float64 array."""
    rows, names, flags = [], [], []
    for c in contacts:
        p, n = c.position, c.normal
        rows.append(
            (
                p.x,
                p.y,
                p.z,
                n.x,
                n.y,
                n.z,
                c.friction,
                c.engagement,
                c.min_normal_force,
                c.max_normal_force,
                c.torsional_friction,
            )
        )
        names.append(c.name)
        flags.append(bool(c.bidirectional))
    return rows, tuple(names), flags


def _plain_numbers(rows):
    """Do :func:`_check_numbers` and :func:`_check_model` pass every row of
    :func:`_contact_rows`?  ``(has_min, has_ceiling, has_torsion)`` (does some contact
    have a force minimum, a ceiling other than 0 or +inf, torsional friction) when they
    do; None when they would raise, and for the rare valid row whose normal, friction
    and engagement sum beyond the largest float (the checks then decide).  The same
    tests on Python floats, several times faster than numpy's on a table this small; a
    test checks that both verdicts agree."""
    has_lo = has_hi = has_gamma = False
    for px, py, pz, nx, ny, nz, mu, s, lo, hi, gamma in rows:
        # (NaN fails every comparison; a finite sum proves its terms finite, and a sum
        # of finite terms that overflows leaves the verdict to the checks themselves)
        if not (
            abs(px) <= POSITION_LIMIT
            and abs(py) <= POSITION_LIMIT
            and abs(pz) <= POSITION_LIMIT
            and math.isfinite(nx + ny + nz + mu + s)
            and 0.0 <= lo <= MODEL_LIMIT
            and 0.0 <= gamma <= MODEL_LIMIT
            and (0.0 <= hi <= MODEL_LIMIT or hi == math.inf)
        ):
            return None
        for x in (px, py, pz, nx, ny, nz, mu, s, lo, hi, gamma):
            if x != 0.0 and -SUBNORMAL_BELOW < x < SUBNORMAL_BELOW:
                return None
        has_lo = has_lo or lo != 0.0
        has_hi = has_hi or (hi != NO_CEILING and hi != math.inf)
        has_gamma = has_gamma or gamma != 0.0
    return has_lo, has_hi, has_gamma


def _first(bad: np.ndarray, names, field, message) -> None:
    """Raise for the first contact ``i`` at which ``bad`` (m, 11) is True in ``field``
    (``(name, columns)`` of :data:`_FIELDS`), if any: ``message(name, i)``."""
    name, cols = field
    rows = np.flatnonzero(bad[:, cols].any(axis=1))
    if rows.size:
        i = int(rows[0])
        raise ConversionError(
            f"geometry.contacts[{i}].{name}", f"{_named(names, i)}{message(name, i)}"
        )


def _check_numbers(table: np.ndarray, names) -> None:
    """The checks of every number of a ContactGeometry (:func:`_contact_rows`), field by
    field in Contact.msg's order: finite (``max_normal_force`` may be +inf, "no
    ceiling"), not subnormal, positions within :data:`POSITION_LIMIT`.  A few whole-table
    tests when all is well."""
    nonfinite = ~np.isfinite(table)
    nonfinite[:, _HI] = np.isnan(table[:, _HI])
    tiny = (table != 0.0) & (np.abs(table) < SUBNORMAL_BELOW)
    if nonfinite.any() or tiny.any():
        for field in _FIELDS:  # (each field's non-finite numbers first, then its subnormal)
            _first(nonfinite, names, field, lambda name, i: _not_finite(name, table[i]))
            _first(tiny, names, field, lambda name, i: f"{_shown(name, table[i])} {_INT_TRAP}")
    far = np.abs(table[:, _POSITION]).max(axis=1) > POSITION_LIMIT
    if far.any():
        i = int(np.flatnonzero(far)[0])
        raise ConversionError(
            f"geometry.contacts[{i}].position",
            f"{_named(names, i)}coordinate magnitude "
            f"{float(np.abs(table[i, _POSITION]).max()):.3g}"
            f" m exceeds the limit POSITION_LIMIT = {POSITION_LIMIT:g} m",
        )


def _check_model(table: np.ndarray, names) -> None:
    """The contact model's numbers of a table of finite numbers (:func:`_check_numbers`)
    are >= 0 and, but for +inf ceilings, within :data:`MODEL_LIMIT`."""
    negative = table < 0.0
    big = np.isfinite(table) & (table > MODEL_LIMIT)
    if (negative[:, _LO:] | big[:, _LO:]).any():
        for field in _MODEL_FIELDS:  # (each field's negative numbers first, then too big)
            _first(negative, names, field, lambda name, i: _negative(name, table[i]))
            _first(
                big,
                names,
                field,
                lambda name, i: (
                    f"{table[i, _column(name)]:.3g} exceeds the limit MODEL_LIMIT = {MODEL_LIMIT:g}"
                ),
            )


def _column(name: str) -> int:
    return dict(_FIELDS)[name].start


def _shown(name: str, row: np.ndarray) -> str:
    """The field ``name`` of a table row as a message shows it (``[nan]``, ``[1. 0. 0.]``)."""
    return np.array2string(np.atleast_1d(row[dict(_FIELDS)[name]]))


def _not_finite(name: str, row: np.ndarray) -> str:
    hint = "; write 0 (or +inf) for no ceiling" if name == "max_normal_force" else ""
    return f"must be finite, got {_shown(name, row)}{hint}"


def _negative(name: str, row: np.ndarray) -> str:
    hint = "; write 0 (or +inf) for no ceiling" if name == "max_normal_force" else ""
    unit = "m" if name == "torsional_friction" else "N"
    return f"must be >= 0 [{unit}], got {float(row[_column(name)])!r}{hint}"


def _contact_model(table: np.ndarray) -> dict:
    """The normal force bounds and soft-finger coefficients of a checked contact table
    (:func:`_contact_rows`) as keyword arguments of :class:`flrs_core.Grasp`, only those
    some contact uses (``{}`` for today's model); ``max_normal_force`` 0 or +inf becomes
    +inf (no ceiling).  (A minimum above the ceiling, a minimum or torsion on a
    bidirectional contact: the Grasp refuses them, naming the contact.)"""
    lo, hi, gamma = table[:, _LO], table[:, _HI], table[:, _GAMMA]
    model = {}
    if lo.any():
        model["min_normal_force"] = lo.copy()
    ceiling = (hi != NO_CEILING) & (hi != np.inf)
    if ceiling.any():
        model["max_normal_force"] = np.where(ceiling, hi, np.inf)
    if gamma.any():
        model["torsional_friction"] = gamma.copy()
    return model


def geometry_from_lists(
    positions,
    normals,
    friction,
    *,
    engagement=(),
    bidirectional=(),
    frame_id: str = "",
    names=(),
    min_normal_force=(),
    max_normal_force=(),
    torsional_friction=(),
    stamp_ns: int = 0,
) -> ContactGeometry:
    """ContactGeometry from flat parameter lists (as in ``config/solver_node.yaml``).

    ``positions`` and ``normals`` are flat ``[x0, y0, z0, x1, ...]`` lists; ``friction``
    holds one value for every contact or one per contact; ``engagement`` is empty (all
    1) or one per contact; ``bidirectional`` is empty (all False) or one per contact.
    ``min_normal_force``, ``max_normal_force`` [N] and ``torsional_friction`` [m] are
    empty (the defaults 0, no ceiling, 0), one value for every contact, or one per
    contact; ``max_normal_force`` 0 (or +inf) = no ceiling, as in Contact.msg.
    ``names`` is empty or ``[""]`` (all unnamed), or one per contact.  ``stamp_ns``
    becomes ``header.stamp``.  Raises :class:`ConversionError` on inconsistent lengths
    (the values themselves are checked by :func:`geometry_to_grasp`).
    """
    positions = list(positions)
    normals = list(normals)
    friction = list(friction)
    engagement = list(engagement)
    bidirectional = list(bidirectional)
    names = list(names)
    if len(positions) % 3:
        raise ConversionError(
            "geometry.positions", f"needs 3 numbers per contact, got {len(positions)} numbers"
        )
    m = len(positions) // 3
    if len(normals) != 3 * m:
        raise ConversionError(
            "geometry.normals", f"needs {3 * m} numbers for {m} contacts, got {len(normals)}"
        )
    if len(friction) == 1:
        friction = friction * m
    if len(friction) != m:
        raise ConversionError(
            "geometry.friction", f"needs 1 or {m} values for {m} contacts, got {len(friction)}"
        )
    if not engagement:
        engagement = [1.0] * m
    if len(engagement) != m:
        raise ConversionError(
            "geometry.engagement", f"needs 0 or {m} values for {m} contacts, got {len(engagement)}"
        )
    if not bidirectional:
        bidirectional = [False] * m
    if len(bidirectional) != m:
        raise ConversionError(
            "geometry.bidirectional",
            f"needs 0 or {m} values for {m} contacts, got {len(bidirectional)}",
        )
    if not names or names == [""]:
        names = [""] * m
    if len(names) != m:
        raise ConversionError(
            "geometry.names",
            f"needs one name per contact ({m}), or [''] for unnamed contacts; got {len(names)}",
        )
    model = {}
    for field, values, default in (
        ("min_normal_force", min_normal_force, 0.0),
        ("max_normal_force", max_normal_force, NO_CEILING),
        ("torsional_friction", torsional_friction, 0.0),
    ):
        values = list(values)
        if not values:
            values = [default]
        if len(values) == 1:
            values = values * m
        if len(values) != m:
            raise ConversionError(
                f"geometry.{field}",
                f"needs 1 value (every contact) or {m} (one per contact), got {len(values)}",
            )
        model[field] = values
    msg = ContactGeometry()
    msg.header.frame_id = frame_id
    set_time(msg.header.stamp, stamp_ns)
    msg.contacts = [
        Contact(
            name=str(names[i]),
            position=Point(
                x=float(positions[3 * i]),
                y=float(positions[3 * i + 1]),
                z=float(positions[3 * i + 2]),
            ),
            normal=Vector3(
                x=float(normals[3 * i]), y=float(normals[3 * i + 1]), z=float(normals[3 * i + 2])
            ),
            friction=float(friction[i]),
            engagement=float(engagement[i]),
            bidirectional=bool(bidirectional[i]),
            min_normal_force=float(model["min_normal_force"][i]),
            max_normal_force=float(model["max_normal_force"][i]),
            torsional_friction=float(model["torsional_friction"][i]),
        )
        for i in range(m)
    ]
    return msg


def grasp_to_geometry(
    grasp: flrs_core.Grasp, frame_id: str = "", stamp: Time | None = None, names=None
) -> ContactGeometry:
    """ContactGeometry message describing ``grasp`` in the frame ``frame_id``.

    ``names`` (one per contact) default to a :class:`ContactGrasp`'s, else empty.  No
    ceiling (+inf) is written 0, as Contact.msg says: the message holds no inf.
    """
    msg = ContactGeometry()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    if names is None:
        names = getattr(grasp, "names", None) or ("",) * grasp.m
    hi = np.where(np.isinf(grasp.max_normal_force), NO_CEILING, grasp.max_normal_force)
    msg.contacts = [
        Contact(
            name=str(name),
            position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            normal=Vector3(x=float(n[0]), y=float(n[1]), z=float(n[2])),
            friction=float(mu),
            engagement=float(s),
            bidirectional=bool(b),
            min_normal_force=float(lo_i),
            max_normal_force=float(hi_i),
            torsional_friction=float(g),
        )
        for name, p, n, mu, s, b, lo_i, hi_i, g in zip(
            names,
            grasp.positions,
            grasp.normals,
            grasp.friction,
            grasp.engagement,
            grasp.bidirectional,
            grasp.min_normal_force,
            hi,
            grasp.torsional_friction,
        )
    ]
    return msg


# --------------------------------------------------------------------------------------
# Wrenches
# --------------------------------------------------------------------------------------


def wrench_to_array(msg) -> np.ndarray:
    """geometry_msgs/Wrench or WrenchStamped -> Q = (force [N], torque [N m]) (6,) float64.

    Raises :class:`ConversionError` if a component is not finite or larger in magnitude
    than :data:`WRENCH_LIMIT`.
    """
    w = msg.wrench if hasattr(msg, "wrench") else msg
    f, t = w.force, w.torque
    fx, fy, fz, tx, ty, tz = values = (f.x, f.y, f.z, t.x, t.y, t.z)
    lim = WRENCH_LIMIT
    tiny = SUBNORMAL_BELOW
    # A NaN fails every comparison, so it takes the slow path below as well.
    if (
        -lim <= fx <= lim
        and -lim <= fy <= lim
        and -lim <= fz <= lim
        and -lim <= tx <= lim
        and -lim <= ty <= lim
        and -lim <= tz <= lim
    ) and not (
        0.0 < abs(fx) < tiny
        or 0.0 < abs(fy) < tiny
        or 0.0 < abs(fz) < tiny
        or 0.0 < abs(tx) < tiny
        or 0.0 < abs(ty) < tiny
        or 0.0 < abs(tz) < tiny
    ):
        return np.array(values, dtype=np.float64)
    names = ("force.x", "force.y", "force.z", "torque.x", "torque.y", "torque.z")
    for name, x in zip(names, values):
        if not math.isfinite(x):
            raise ConversionError(f"wrench.{name}", f"must be finite, got {x}")
        if abs(x) > WRENCH_LIMIT:
            raise ConversionError(
                f"wrench.{name}", f"magnitude {abs(x):.3g} exceeds the limit {WRENCH_LIMIT:g}"
            )
        if 0.0 < abs(x) < tiny:
            raise ConversionError(f"wrench.{name}", f"{x!r} {_INT_TRAP}")
    raise ConversionError("wrench", f"must be finite, got {values}")  # pragma: no cover


def array_to_wrench(q) -> Wrench:
    """(6,) (force [N], torque [N m]) -> geometry_msgs/Wrench."""
    q = np.asarray(q, dtype=np.float64).reshape(6)
    w = Wrench()
    w.force.x, w.force.y, w.force.z = float(q[0]), float(q[1]), float(q[2])
    w.torque.x, w.torque.y, w.torque.z = float(q[3]), float(q[4]), float(q[5])
    return w


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------


def result_to_forces(
    result,
    *,
    stamp: Time,
    frame_id: str,
    command_stamp: Time | None = None,
    solve_time: float = 0.0,
    grasp: flrs_core.Grasp | None = None,
    capacity: float | None = None,
) -> ContactForces:
    """ContactForces message from a :class:`flrs_core.SolveResult`.

    ``converged`` is true only when the status is ``CONVERGED``.  Forces and torques are
    in the object frame ``frame_id``, in the order of the geometry's contacts.  See
    :func:`fill_forces` for ``grasp`` and ``capacity``.
    """
    msg = ContactForces()
    msg.header.stamp = stamp
    if command_stamp is not None:
        msg.command_stamp = command_stamp
    return fill_forces(
        msg, result, frame_id=frame_id, solve_time=solve_time, grasp=grasp, capacity=capacity
    )


def fill_forces(
    msg: ContactForces,
    result,
    *,
    frame_id: str,
    stamp_ns: int | None = None,
    command_stamp: Time | None = None,
    solve_time: float = 0.0,
    grasp: flrs_core.Grasp | None = None,
    capacity: float | None = None,
) -> ContactForces:
    """Write a :class:`flrs_core.SolveResult` into an existing ContactForces; returns it.

    The streaming node reuses one message (and its Vector3 objects) for every solve:
    building a fresh ContactForces with m Vector3 costs several times the solve itself
    in Python.  ``stamp_ns`` (when given) becomes ``header.stamp``; ``command_stamp``
    (when given) is copied field by field.  ``grasp``, the grasp solved (a
    :class:`ContactGrasp`), gives ``names`` and ``geometry_stamp`` (None or a plain
    Grasp: empty names, zero stamp); ``capacity`` from flrs_core (None: not computed)
    becomes ``capacity`` by :func:`capacity_value`.  Every field is written, so a reused
    message keeps nothing of an earlier solve.  Same content as :func:`result_to_forces`.
    """
    if stamp_ns is not None:
        set_time(msg.header.stamp, stamp_ns)
    msg.header.frame_id = frame_id
    if command_stamp is not None:
        cs = msg.command_stamp
        cs.sec = command_stamp.sec
        cs.nanosec = command_stamp.nanosec
    flat = np.asarray(result.forces, dtype=np.float64).reshape(-1).tolist()
    margin = np.asarray(result.friction_margin, dtype=np.float64).reshape(-1).tolist()
    # Point contacts only: every solver's torques are zero (SolveResult.torques), so
    # they are not read (about 5 us a message).
    torques = None
    if grasp is None or grasp.has_soft_contacts:
        torques = np.asarray(result.torques, dtype=np.float64).reshape(-1).tolist()
    # hypot is NaN or inf iff some force is (or the norm overflows), and the sum of the
    # margins is finite unless one is inf (a bi-directional contact) or NaN: two checks
    # in pure Python (numpy's isfinite/clip on arrays this small cost ~10 us a message).
    norm = math.hypot(*flat) if flat else 0.0
    bad = not norm <= FLOAT_MAX or (
        torques is not None and not -FLOAT_MAX <= sum(torques) <= FLOAT_MAX
    )
    if not bad and not -FLOAT_MAX <= sum(margin) <= FLOAT_MAX:
        bad = any(x != x for x in margin)
        margin = [min(max(x, -FLOAT_MAX), FLOAT_MAX) for x in margin]
    if bad:
        # Never published: NaN or inf forces (or a NaN margin) are a solver failure.
        cs = command_stamp if command_stamp is not None else msg.command_stamp
        out = status_forces(
            ContactForces.STATUS_SOLVER_ERROR,
            f"the solver returned non-finite forces, torques or margins (its status: "
            f"{getattr(result.status, 'value', result.status)}, {result.message}); none "
            "are published",
            stamp=ns_to_time(time_to_ns(msg.header.stamp)),
            frame_id=frame_id,
            command_stamp=ns_to_time(time_to_ns(cs)),
            method=str(result.method),
        )
        out.solve_time = float(solve_time)
        return out
    m = len(flat) // 3
    vectors = msg.forces
    if len(vectors) != m:
        vectors = [Vector3() for _ in range(m)]
        msg.forces = vectors
    for i, v in enumerate(vectors):
        v.x = flat[3 * i]
        v.y = flat[3 * i + 1]
        v.z = flat[3 * i + 2]
    msg.friction_margin = array("d", margin)
    msg.torques = array("d", bytes(8 * m)) if torques is None else array("d", torques)
    names = getattr(grasp, "names", None)
    msg.names = list(names) if names is not None and len(names) == m else [""] * m
    gs = msg.geometry_stamp
    gs.sec, gs.nanosec = divmod(getattr(grasp, "stamp_ns", 0), 1_000_000_000)
    msg.capacity = (
        ContactForces.CAPACITY_NOT_COMPUTED if capacity is None else (capacity_value(capacity))
    )
    status = STATUS_CODES.get(result.status)
    msg.status = status if status is not None else status_code(result.status)
    msg.converged = msg.status == ContactForces.STATUS_CONVERGED
    msg.message = str(result.message)
    msg.method = str(result.method)
    msg.iterations = max(0, min(int(result.iterations), 2**32 - 1))
    msg.solve_time = float(solve_time)
    residual = float(result.residual)
    msg.residual = residual if math.isfinite(residual) else FLOAT_MAX
    msg.force_norm = norm
    return msg


def status_forces(
    status: int,
    message: str,
    *,
    stamp: Time,
    frame_id: str = "",
    command_stamp: Time | None = None,
    method: str = "",
) -> ContactForces:
    """ContactForces without forces, for NO_COMMAND, STALE_COMMAND, INVALID_INPUT, ..."""
    msg = ContactForces()
    msg.header = Header(stamp=stamp, frame_id=frame_id)
    if command_stamp is not None:
        msg.command_stamp = command_stamp
    msg.status = int(status)
    msg.converged = False
    msg.message = message
    msg.method = method
    return msg


def forces_to_array(msg: ContactForces) -> np.ndarray:
    """ContactForces.forces -> (m, 3) array [N]."""
    return np.array([(f.x, f.y, f.z) for f in msg.forces], dtype=np.float64).reshape(-1, 3)

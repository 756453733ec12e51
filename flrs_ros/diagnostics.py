"""solver_node's diagnostics report, computed from its state: plain Python, no rclpy.

The node gathers a :class:`SolverState` once per ``diagnostics_rate`` tick and publishes
what :func:`report` makes of it as one ``diagnostic_msgs/DiagnosticStatus``: a level, a
one-line message and the key/value pairs.  The levels are the bytes of
``DiagnosticStatus.OK/WARN/ERROR/STALE``.

Level, first rule that applies:

1. ERROR -- no geometry, a solver error in the window, or the latest output is a solver
   error;
2. OK -- the node is not active ("inactive: not publishing contact forces");
3. OK -- no wrench command yet (idle, not stale);
4. STALE -- the latest command is older than ``command_timeout`` (when > 0);
5. WARN -- a solve in the window did not converge, the latest output did not, inputs
   were rejected, or the latest command was;
6. OK -- every solve converged.

Peers that DDS did not match (incompatible QoS or type) raise OK to WARN and are named
in the message.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["OK", "WARN", "ERROR", "STALE", "Window", "SolverState", "report", "level_and_message"]

#: ``diagnostic_msgs/DiagnosticStatus`` levels (its ``byte`` constants).
OK, WARN, ERROR, STALE = b"\x00", b"\x01", b"\x02", b"\x03"

#: Kinds of rejected input, each with its count and last reason.
REJECT_KINDS = ("wrench", "geometry", "request", "parameter")


class Window:
    """Solver statistics between two diagnostics reports."""

    __slots__ = (
        "solves",
        "converged",
        "iterations_sum",
        "iterations_max",
        "time_sum",
        "time_max",
        "fallbacks",
        "rejected",
        "errors",
    )

    def __init__(self):
        self.solves = self.converged = self.iterations_sum = self.iterations_max = 0
        self.time_sum = self.time_max = 0.0
        self.fallbacks = self.rejected = self.errors = 0

    def record(self, converged: bool, iterations: int, seconds: float, fallbacks: int) -> None:
        """Count one solve that returned a result (``seconds``: its wall time)."""
        self.solves += 1
        if converged:
            self.converged += 1
        self.iterations_sum += iterations
        if iterations > self.iterations_max:
            self.iterations_max = iterations
        self.time_sum += seconds
        if seconds > self.time_max:
            self.time_max = seconds
        self.fallbacks += fallbacks

    @property
    def converged_share(self) -> float | None:
        """Converged solves / solves, None without solves."""
        return self.converged / self.solves if self.solves else None


@dataclass
class SolverState:
    """What the report is made of, as solver_node has it at one instant.

    ``command`` is the latest wrench command or None: any object with ``origin_ns`` (the
    instant its age counts from), ``received_ns`` and ``rejected`` (its rejection reason
    or ""). Times are integer nanoseconds of the node's clock.  ``last_status`` is the
    lower-case status name of the latest output (None: none yet).
    """

    now_ns: int
    window: Window
    method: str
    lifecycle_state: str
    active: bool
    contacts: int | None  # None: no geometry
    frame_id: str = ""
    geometry_ns: int | None = None
    command: object = None
    command_timeout: float = 0.0
    last_status: str | None = None
    last_converged: bool = False
    #: "wrench publishers" / "contact_forces subscribers" -> count not matched by DDS.
    unmatched: dict = field(default_factory=dict)
    solves_total: int = 0
    fallbacks_total: int = 0
    commands_received: int = 0
    solver_errors: int = 0
    ticks_made_up: int = 0
    callback_errors: int = 0
    rejected: dict = field(default_factory=lambda: dict.fromkeys(REJECT_KINDS, 0))
    last_reason: dict = field(default_factory=lambda: dict.fromkeys(REJECT_KINDS, ""))
    #: "zero_stamp" / "future_stamp" / "past_stamp" -> commands timed from receipt.
    clock_notes: dict = field(
        default_factory=lambda: {"zero_stamp": 0, "future_stamp": 0, "past_stamp": 0}
    )
    clock_note: str = ""

    def age(self, since_ns: int | None) -> float | None:
        """Seconds from ``since_ns`` to now, None for None."""
        return None if since_ns is None else (self.now_ns - since_ns) * 1e-9

    @property
    def command_age(self) -> float | None:
        return None if self.command is None else self.age(self.command.origin_ns)


def _health(s: SolverState) -> tuple[bytes, str]:
    """Level and message before unmatched peers are considered (rules 1-6)."""
    w, cmd = s.window, s.command
    if w.errors or s.contacts is None or s.last_status == "solver_error":
        return ERROR, ("no geometry" if s.contacts is None else f"{w.errors} solver errors")
    if not s.active:
        return OK, f"{s.lifecycle_state}: not publishing contact forces"
    if cmd is None:
        return OK, "idle: no wrench command yet"
    age = s.command_age
    if s.command_timeout > 0.0 and age > s.command_timeout:
        return STALE, f"command {age:.2f} s old"
    share = w.converged_share
    last_failed = s.last_status is not None and not s.last_converged
    parts = []
    if share is not None and share < 1.0:
        parts.append(f"converged {share:.0%} of {w.solves} solves")
    elif last_failed:
        parts.append(f"last result {s.last_status}")
    if w.rejected:
        parts.append(f"{w.rejected} inputs rejected")
    if cmd.rejected:
        parts.append("latest command rejected")
    if parts:
        return WARN, "; ".join(parts)
    return OK, f"{w.solves} solves, all converged"


def level_and_message(s: SolverState) -> tuple[bytes, str]:
    """The report's level and message (see the module docstring)."""
    level, text = _health(s)
    if s.unmatched:
        if level == OK:
            level = WARN
        text = "; ".join(
            [text]
            + [
                f"{n} {what} not matched (incompatible QoS or type?)"
                for what, n in s.unmatched.items()
            ]
        )
    return level, text


def _fmt(x, spec: str) -> str:
    return "n/a" if x is None else format(x, spec)


def values(s: SolverState) -> list[tuple[str, str]]:
    """The report's key/value pairs, in their published order."""
    w, cmd = s.window, s.command
    n = w.solves
    if cmd is None:
        age_from = "none"
    else:
        age_from = "receipt" if cmd.origin_ns == cmd.received_ns else "header.stamp"
    return [
        ("method", s.method),
        ("contacts", "0" if s.contacts is None else str(s.contacts)),
        ("frame_id", s.frame_id),
        ("solves", str(n)),
        ("converged_share", _fmt(w.converged_share, ".4f")),
        ("iterations_mean", _fmt(w.iterations_sum / n if n else None, ".3g")),
        ("iterations_max", str(w.iterations_max)),
        ("solve_time_mean_ms", _fmt(w.time_sum / n * 1e3 if n else None, ".4g")),
        ("solve_time_max_ms", _fmt(w.time_max * 1e3 if n else None, ".4g")),
        ("fallbacks", str(w.fallbacks)),
        ("fallbacks_total", str(s.fallbacks_total)),
        ("solves_total", str(s.solves_total)),
        ("commands_received", str(s.commands_received)),
        *((f"rejected_{kind}", str(s.rejected[kind])) for kind in REJECT_KINDS),
        ("rejected_inputs", str(sum(s.rejected.values()))),
        *((f"last_rejected_{kind}", s.last_reason[kind]) for kind in REJECT_KINDS),
        ("lifecycle_state", s.lifecycle_state),
        ("command_age_from", age_from),
        ("commands_with_zero_stamp", str(s.clock_notes["zero_stamp"])),
        ("commands_stamped_in_future", str(s.clock_notes["future_stamp"])),
        ("commands_stamped_by_another_clock", str(s.clock_notes["past_stamp"])),
        ("clock_note", s.clock_note),
        ("solver_errors", str(s.solver_errors)),
        ("stream_ticks_made_up", str(s.ticks_made_up)),
        ("callback_errors", str(s.callback_errors)),
        ("command_age_s", _fmt(s.command_age, ".4f")),
        ("geometry_age_s", _fmt(s.age(s.geometry_ns), ".4f")),
        ("last_status", "none" if s.last_status is None else s.last_status),
        ("unmatched_wrench_publishers", str(s.unmatched.get("wrench publishers", 0))),
        ("unmatched_forces_subscribers", str(s.unmatched.get("contact_forces subscribers", 0))),
    ]


def report(s: SolverState) -> tuple[bytes, str, list[tuple[str, str]]]:
    """``(level, message, [(key, value), ...])`` of one diagnostics report."""
    level, text = level_and_message(s)
    return level, text, values(s)

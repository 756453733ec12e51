"""The picture of a load generator run: latency histogram, forces and status over time.

Plain numpy and matplotlib (no rclpy), drawn on a ``matplotlib.figure.Figure`` with the
Agg canvas, so that neither pyplot's global state nor a display is involved.
matplotlib is optional (the ``plots`` extra): :func:`missing_matplotlib` says so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["missing_matplotlib", "write_run_png"]


def missing_matplotlib() -> str | None:
    """Why no picture can be drawn here (matplotlib not installed), or None."""
    try:
        import matplotlib  # noqa: F401
        from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
    except ImportError:
        return "matplotlib is not installed (pip install 'flrs_ros[plots]')"
    return None


def write_run_png(
    path, *, sent_s, latency_ms, status, forces, status_names: dict, title: str = ""
) -> Path:
    """Draw one run into ``path`` (PNG) and return it.

    ``sent_s`` (n,) send times [s] from the first command; ``latency_ms`` (n,) NaN for
    unanswered; ``status`` (n,) int, -1 for unanswered; ``forces`` a list of n arrays
    (m_i, 3) [N] or None; ``status_names`` maps status codes to names.  Panels: the
    latency histogram of the answered commands, the magnitude of each contact's force
    over time, and the status of each command over time.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    sent_s = np.asarray(sent_s, dtype=float)
    latency_ms = np.asarray(latency_ms, dtype=float)
    status = np.asarray(status, dtype=int)
    fig = Figure(figsize=(9.0, 9.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax_lat, ax_f, ax_st = fig.subplots(3, 1)
    if title:
        fig.suptitle(title, fontsize=10)

    answered = np.isfinite(latency_ms)
    lat = latency_ms[answered]
    if lat.size:
        ax_lat.hist(lat, bins=min(60, max(10, lat.size // 20)), color="tab:blue")
        for q, style in ((50, "-"), (99, "--")):
            v = float(np.percentile(lat, q))
            ax_lat.axvline(v, color="k", linestyle=style, linewidth=1, label=f"p{q} {v:.3g} ms")
        ax_lat.legend(fontsize=8)
    else:
        ax_lat.text(0.5, 0.5, "no answers", ha="center", va="center", transform=ax_lat.transAxes)
    ax_lat.set_xlabel("latency, command sent to answer received [ms]")
    ax_lat.set_ylabel("commands")
    ax_lat.set_title(f"latency ({int(answered.sum())} of {len(latency_ms)} answered)", fontsize=9)

    m = max((len(f) for f in forces if f is not None), default=0)
    for j in range(m):
        t, mag = [], []
        for ti, f in zip(sent_s, forces):
            if f is not None and len(f) > j:
                t.append(ti)
                mag.append(float(np.linalg.norm(f[j])))
        ax_f.plot(t, mag, ".", markersize=3, label=f"contact {j}")
    if m:
        ax_f.legend(fontsize=8, ncol=min(m, 6))
    ax_f.set_xlabel("command sent [s]")
    ax_f.set_ylabel("|f| [N]")
    ax_f.set_title("force magnitude per contact", fontsize=9)

    codes = sorted(set(status.tolist()) | {-1})
    row = {c: i for i, c in enumerate(codes)}
    ax_st.plot(sent_s, [row[c] for c in status], "|", markersize=8)
    ax_st.set_yticks(range(len(codes)))
    ax_st.set_yticklabels(
        [("unanswered" if c < 0 else status_names.get(c, str(c))) for c in codes], fontsize=8
    )
    ax_st.set_ylim(-0.5, len(codes) - 0.5)
    ax_st.set_xlabel("command sent [s]")
    ax_st.set_title("status per command", fontsize=9)
    for ax in (ax_f, ax_st):
        if sent_s.size:
            ax.set_xlim(0.0, max(float(sent_s.max()), 1e-3))

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path

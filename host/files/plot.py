"""PNG plot of a telemetry log: theta, x and u against time (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from host.errors import LogFileError
from host.files import logfile
from host.link import protocol as P


def _limit_lines(ax, value: float, label: str) -> None:
    """A limit the firmware enforces: dashed red lines at +-value, labelled once."""
    for sign in (-1, 1):
        ax.axhline(sign * value, color="r", lw=0.6, ls="--", label=label if sign > 0 else None)


def plot(csv_path: str | Path, out: str | Path | None = None, marks: list[tuple[float, str]] | None = None) -> Path:
    """theta, x, u against the log's time; the limits the firmware enforces as labelled dashed lines, RUNNING
        shaded green and FAULT red (labelled with the fault), and ``marks`` [(t_s, label)] (e.g. a push) as
        labelled vertical lines, and the log's command events (``# event`` lines) as thin orange lines with their
    text. Returns the PNG's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    meta, params, c = logfile.read(csv_path)
    out = Path(out) if out else Path(csv_path).with_suffix(".png")
    t = c["t_s"]
    fig, (a1, a2, a3) = plt.subplots(3, 1, sharex=True, figsize=(10, 8))
    if "theta_raw" in c and np.isfinite(c["theta_raw"]).any():
        a1.step(t, np.degrees(c["theta_raw"]), where="post", lw=0.8, color="0.6", label="raw (Gray code)")
    a1.plot(t, np.degrees(c["theta"]), lw=1.2, label="estimated θ")
    a1.set_ylabel("θ [deg]")
    if "angle_limit" in params:
        _limit_lines(a1, np.degrees(params["angle_limit"]), f"angle_limit ±{np.degrees(params['angle_limit']):.1f}°")
    a1.legend(loc="upper right", fontsize=8)
    if "x_raw" in c and np.isfinite(c["x_raw"]).any():
        a2.step(t, c["x_raw"], where="post", lw=0.8, color="0.6", label="raw (count × m/count)")
    a2.plot(t, c["x"], lw=1.2, label="estimated x")
    if "cart_soft_limit" in params:
        _limit_lines(a2, params["cart_soft_limit"], f"cart_soft_limit ±{params['cart_soft_limit']:g} m")
    a2.set_ylabel("x [m]")
    a2.legend(loc="upper right", fontsize=8)
    a3.plot(t, c["u"], lw=1.0, label="u applied")
    if "u_max" in params:
        _limit_lines(a3, params["u_max"], f"u_max ±{params['u_max']:g} N")
    a3.set_ylabel("u [N]")
    a3.set_xlabel("t [s]")
    # shade the RUNNING and FAULT stretches
    if "state" in c and len(t):
        running = c["state"] == P.STATE["RUNNING"]
        fault = c["state"] == P.STATE["FAULT"]
        faults = sorted({P.fault_name(int(f)) for f in c["fault"][fault]}) if "fault" in c else []
        for i, ax in enumerate((a1, a2, a3)):
            ax.fill_between(
                t,
                0,
                1,
                where=running,
                transform=ax.get_xaxis_transform(),
                color="g",
                alpha=0.06,
                step="post",
                lw=0,
                label="RUNNING" if i == 2 and running.any() else None,
            )
            ax.fill_between(
                t,
                0,
                1,
                where=fault,
                transform=ax.get_xaxis_transform(),
                color="r",
                alpha=0.12,
                step="post",
                lw=0,
                label=f"FAULT {', '.join(faults)}" if i == 2 and fault.any() else None,
            )
            ax.grid(True, lw=0.3)
    for tm, label in marks or []:
        for i, ax in enumerate((a1, a2, a3)):
            ax.axvline(tm, color="m", lw=1.0, ls=":", label=label if i == 0 else None)
    # the log's events (commands any client sent, refusals): a thin line each, the text at the top of θ's axes
    for ev in meta.get("events", []):
        if ev.get("kind") not in ("command", "refused", "note") or ev.get("t_s") is None:
            continue
        for ax in (a1, a2, a3):
            ax.axvline(ev["t_s"], color="tab:orange" if ev["kind"] != "refused" else "r", lw=0.7, ls="-.")
        a1.annotate(
            str(ev.get("text", ""))[:40],
            (ev["t_s"], 1.0),
            xycoords=("data", "axes fraction"),
            rotation=90,
            va="top",
            ha="right",
            fontsize=6,
            color="tab:orange",
        )
    for ax in (a1, a2, a3):
        ax.legend(loc="upper right", fontsize=8)
    title = f"{Path(csv_path).name}"
    if meta.get("start_time"):
        title += f" — {meta['start_time']}"
    if meta.get("firmware_version"):
        title += f" — firmware {meta['firmware_version']}"
    if "end_dropped" in meta:
        title += f" — dropped {meta['end_dropped']}"
    if str(meta.get("end_complete", "True")) == "False":
        title += " — INCOMPLETE (cut short)"
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    try:
        fig.savefig(out, dpi=110)
    except OSError as e:
        raise LogFileError(f"{out}: cannot write the plot: {e.strerror}") from None
    finally:
        plt.close(fig)
    return out

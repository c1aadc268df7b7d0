"""PNG plot of a telemetry log: theta, x and u against time (matplotlib, Agg backend)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from host.link import logfile
from host.link import protocol as P


def plot(csv_path: str | Path, out: str | Path | None = None) -> Path:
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
        for s in (-1, 1):
            a1.axhline(s * np.degrees(params["angle_limit"]), color="r", lw=0.6, ls="--")
    a1.legend(loc="upper right", fontsize=8)
    if "x_raw" in c and np.isfinite(c["x_raw"]).any():
        a2.step(t, c["x_raw"], where="post", lw=0.8, color="0.6", label="raw (count × m/count)")
    a2.plot(t, c["x"], lw=1.2, label="estimated x")
    if "cart_soft_limit" in params:
        for s in (-1, 1):
            a2.axhline(s * params["cart_soft_limit"], color="r", lw=0.6, ls="--")
    a2.set_ylabel("x [m]")
    a2.legend(loc="upper right", fontsize=8)
    a3.plot(t, c["u"], lw=1.0, label="u applied")
    if "u_max" in params:
        for s in (-1, 1):
            a3.axhline(s * params["u_max"], color="r", lw=0.6, ls="--")
    a3.set_ylabel("u [N]")
    a3.set_xlabel("t [s]")
    # shade the RUNNING stretches
    if "state" in c and len(t):
        running = c["state"] == P.STATE["RUNNING"]
        for ax in (a1, a2, a3):
            ax.fill_between(t, 0, 1, where=running, transform=ax.get_xaxis_transform(), color="g", alpha=0.06,
                            step="post", lw=0)
            ax.grid(True, lw=0.3)
    title = f"{Path(csv_path).name}"
    if meta.get("start_time"):
        title += f" — {meta['start_time']}"
    if meta.get("firmware_version"):
        title += f" — firmware {meta['firmware_version']}"
    if "end_dropped" in meta:
        title += f" — dropped {meta['end_dropped']}"
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out

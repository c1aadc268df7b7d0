"""The range of rigs a fixed design holds: its frontier in pendulum length and drive gain (issue 20 item 4).

    python -m benchmarks.default_frontier                      # the firmware's shipped defaults
    python -m benchmarks.default_frontier --params rig.toml    # a file written by `pendulum gains --out`
    python -m benchmarks.default_frontier --json out.json      # also every figure as JSON

The real seed 002 rig is probably not Table I's (docs/reproduction.md): its printed poles (+-2.8385) mean an
equivalent pendulum length L = (I + m l^2) / (m l) of about 1.2 m, where Table I gives 5.49 m.  This runs one
fixed parameter set on the simulated board (:class:`host.sim_plant.SimBoard`, the firmware's own core, through
the control benchmark's helpers: :func:`benchmarks.control_benchmark.stays_up` and the rig of
:mod:`benchmarks.rig`) on a grid of plants made from Table I by changing only the pendulum's inertia,
I = m l (L - l) (M, m, l, b kept), for

* L in {1.0, 1.2, 1.5, 2.0, 3.0, 4.0, 5.49, 6.0} m, and
* the drive's gain (actuator_full_scale) x {0.8, 1.0, 1.2} of the nominal 30 N; the firmware still believes
  the nominal full scale (``u_full_scale`` 30 N, ``u_max`` 30 N), so the gain is an error it does not know of;

each released from rest at 0.005 rad and at 0.02 rad, 20 s with the control benchmark's standard push (20 N
for 0.2 s) at 10 s, the bench's supervisor limits (:data:`benchmarks.rig.BENCH_SUPERVISOR`), no added noise.
A cell is "up" when the run stays RUNNING inside the rig's limits for the whole 20 s (the robustness grid's
criterion, :func:`benchmarks.control_benchmark.robustness`), else "fell" with when and the fault that ended it
(``limits``: the plant left +-0.354 rad or +-0.46 m while the board was still RUNNING).  Next to it the peak
\\|theta\\| and \\|x\\| of the plant's true state over the steady part, 5-10 s (after the release transient,
before the push).

It prints figures; it asserts nothing about them (the tests of the shipped default's range are in
tests/test_default_range.py).  About 2 minutes on one core for the 48 cells.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from host.model.catalog import load_model

from . import rig
from .control_benchmark import MODEL, PUSH, shipped_default

LENGTHS = (1.0, 1.2, 1.5, 2.0, 3.0, 4.0, 5.49, 6.0)  # m, the equivalent pendulum length
GAINS = (0.8, 1.0, 1.2)  # actual / believed drive full scale
RELEASES = (0.005, 0.02)  # rad, from rest
SECONDS = 20.0
PUSH_AT = 10.0
STEADY = (5.0, 10.0)  # s after the release: the window of the peaks
U_MAX = 30.0


def inertia_for_length(L: float, m: float, l: float) -> float:
    """The pendulum inertia about its centre of mass that gives the equivalent length L = (I + m l^2)/(m l)."""
    return m * l * (L - l)


def plant(L: float, gain: float):
    """Table I (seed 002) with the pendulum's inertia changed for L and the drive's full scale times gain."""
    nominal = rig.plant_config(MODEL)
    return rig.plant_config(
        MODEL, I=inertia_for_length(L, nominal.m, nominal.l), actuator_full_scale=nominal.actuator_full_scale * gain
    )


def cell(params: dict, L: float, gain: float, theta0: float) -> dict:
    """One run: released at theta0 on the plant (L, gain), the push at PUSH_AT, SECONDS in all."""
    cfg = plant(L, gain)
    values = {**params, "u_max": U_MAX, "u_full_scale": rig.plant_config(MODEL).actuator_full_scale}
    board, _ = rig.start(cfg, values, theta0, capture_window=max(0.05, theta0 + 0.01))
    t0 = board.time_s
    board.push(PUSH[0], PUSH[1], at_s=t0 + PUSH_AT)
    tr = rig.run(board, SECONDS, t0=t0)
    t, x, th = (np.array(v) for v in (tr.t, tr.x, tr.theta))
    w = (t >= STEADY[0]) & (t < STEADY[1])
    steady = tr.fell_at is None or tr.fell_at >= STEADY[1]
    return {
        "L": L,
        "gain": gain,
        "theta0": theta0,
        "up": tr.fell_at is None,
        "fell_at": tr.fell_at,
        "fault": tr.fault,
        "peak_theta": float(np.max(np.abs(th[w]))) if steady and w.any() else None,
        "peak_x": float(np.max(np.abs(x[w]))) if steady and w.any() else None,
    }


def frontier(params: dict, lengths=LENGTHS, gains=GAINS, releases=RELEASES, progress=None) -> list[dict]:
    out = []
    for theta0 in releases:
        for L in lengths:
            for gain in gains:
                c = cell(params, L, gain, theta0)
                out.append(c)
                if progress:
                    progress(c)
    return out


def _cell_text(c: dict) -> str:
    if c["up"]:
        return f"up {c['peak_theta']:.4f} / {c['peak_x']:.3f}"
    return f"fell {c['fell_at']:.1f} s ({c['fault']})"


def markdown(cells: list[dict], title: str) -> str:
    lengths = sorted({c["L"] for c in cells})
    gains = sorted({c["gain"] for c in cells})
    lines = []
    for theta0 in sorted({c["theta0"] for c in cells}):
        lines += [
            "",
            f"{title}, released at {theta0:g} rad (up: peak \\|θ\\| [rad] / peak \\|x\\| [m] over "
            f"{STEADY[0]:g}–{STEADY[1]:g} s; fell: when, the fault):",
            "",
            "| L [m] | " + " | ".join(f"drive ×{g:g}" for g in gains) + " |",
            "| ---: | " + " | ".join("---" for _ in gains) + " |",
        ]
        for L in lengths:
            row = [next(c for c in cells if c["L"] == L and c["gain"] == g and c["theta0"] == theta0) for g in gains]
            lines.append(f"| {L:g} | " + " | ".join(_cell_text(c) for c in row) + " |")
    up = sum(c["up"] for c in cells)
    lines += ["", f"{up}/{len(cells)} cells up."]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--params",
        metavar="FILE",
        help="a parameter file (pendulum gains --out); default: the firmware's shipped defaults (param_table.def)",
    )
    ap.add_argument("--lengths", help=f"comma-separated L [m] (default {','.join(f'{v:g}' for v in LENGTHS)})")
    ap.add_argument("--gains", help=f"comma-separated drive gains (default {','.join(f'{v:g}' for v in GAINS)})")
    ap.add_argument(
        "--releases", help=f"comma-separated release angles [rad] (default {','.join(f'{v:g}' for v in RELEASES)})"
    )
    ap.add_argument("--json", metavar="FILE", help="also write every cell to this JSON file")
    args = ap.parse_args(argv)

    def floats(text, default):
        return tuple(float(v) for v in text.split(",")) if text else default

    if args.params:
        from host.files import paramfile

        params, title = paramfile.read(args.params), args.params
    else:
        params, title = shipped_default(), "shipped defaults (param_table.def)"
    load_model(MODEL)
    t_start = time.time()

    def progress(c):
        print(
            f"[{time.time() - t_start:6.1f} s] L {c['L']:g} m, drive x{c['gain']:g}, theta0 {c['theta0']:g}: "
            + _cell_text(c),
            file=sys.stderr,
            flush=True,
        )

    cells = frontier(
        params, floats(args.lengths, LENGTHS), floats(args.gains, GAINS), floats(args.releases, RELEASES), progress
    )
    print(markdown(cells, title))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"params": title, "cells": cells}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())

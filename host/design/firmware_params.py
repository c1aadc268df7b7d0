"""A design as the firmware's parameter values (names of param_table.def -> values): what a parameter
file written by ``pendulum gains --out`` holds."""

from __future__ import annotations

import binascii
import math
import struct

import numpy as np

from host.design.catch import CATCH_OFF
from host.design.record import Design
from host.errors import DesignError
from host.firmware.defs import core_defines

# A braking stop decelerates at this fraction of what u_max gives the model's cart (the rest is margin for
# the pendulum's reaction and a drive weaker than its model): the firmware's own (core.h).
BRAKE_FRACTION = core_defines()["CORE_BRAKE_FORCE_FRACTION"]


def stopping_params(d: Design) -> dict:
    """The controlled stop's parameters from a design's model (docs/protocol.md "Stopping").

    ``drive_kind`` 1 for a VFD (u is a speed; braking commands 0 and the drive's own ramp stops the cart:
    ``brake_decel`` is the ramp, ``accel_max``, or full scale / (2 tau) without one), else 0 with
    ``cart_mass`` = 1 / b and ``brake_decel`` = BRAKE_FRACTION u_max b, b the model's cart acceleration per
    newton (B[1]); the firmware caps the deceleration at BRAKE_FRACTION u_max / cart_mass whatever u_max
    becomes, and sets its braking loop's gain from cart_mass. Empty when the design has no linear model.
    """
    if d.B is None or not d.u_max:
        return {}
    act = d.actuator or {}
    if act.get("kind") == "vfd":
        accel = float(act.get("accel_max", 0.0) or 0.0)
        decel = accel if accel > 0 else float(act["full_scale"]) / (2.0 * float(act["tau"]))
        return {"drive_kind": 1, "brake_decel": decel}
    b = abs(float(np.asarray(d.B, dtype=float).reshape(-1)[1]))
    if b == 0.0:
        return {}
    return {"drive_kind": 0, "brake_decel": BRAKE_FRACTION * float(d.u_max) * b, "cart_mass": 1.0 / b}


def firmware_params(d: Design) -> dict:
    """The design as firmware parameters (names of param_table.def -> values).

    Parameters
    ----------
    d : Design
        A design without delay (four gains).

    Returns
    -------
    dict
        ``k_x .. k_thetadot``, ``estimator``, ``u_max`` and ``u_full_scale`` (the actuator's output at DAC
        code 4095: newtons, or the full-scale speed in m/s for a VFD, so the firmware's u is in the model's
        unit) and, with an observer, ``obs_a*``, ``obs_b*``, ``obs_l*`` (``obs_l40``, ``obs_l41``: the
        angle-zero error's row, 0 without that state) and the catches' ``kc_*``, ``kw_*``, ``catch_*``,
        ``return_rate`` (without a catch only ``catch_theta_min`` = ``catch_wide_theta`` = :data:`CATCH_OFF`),
        the noise design's start (``held_start``, ``capture_ticks``, ``kf_*``: ``Design.start``) and ``design_id``
        (:func:`design_id`: nonzero, so the firmware arms on these gains).

    Raises
    ------
    DesignError
        For a one-sample-delay design (five gains), which the firmware cannot run.
    """
    if d.delay or d.K.shape[1] != 4:
        raise DesignError(
            "a one-sample-delay design has 5 gains; the firmware applies u in the "
            "same tick and takes 4 (design without the delay to write a parameter file)"
        )
    out = {"k_x": d.K[0, 0], "k_xdot": d.K[0, 1], "k_theta": d.K[0, 2], "k_thetadot": d.K[0, 3]}
    if d.catch is None:
        out["catch_theta_min"] = out["catch_wide_theta"] = CATCH_OFF
    else:
        out.update({k: v for k, v in d.catch.items() if k != "scale"})
    if d.actuator is not None:
        u_max = math.inf if d.u_max is None else float(d.u_max)
        out["u_max"] = min(u_max, float(d.actuator["full_scale"]))
        out["u_full_scale"] = float(d.actuator["full_scale"])
        if d.actuator.get("kind", "force") == "force":
            # the firmware adds this to |u| while RUNNING: the drive's dead band and the cart's Coulomb friction
            out["u_comp"] = float(d.actuator.get("deadband", 0.0) or 0.0) + float(d.coulomb)
    out.update(stopping_params(d))
    if d.observer is None:
        out["estimator"] = 0
        return _with_design_id(out)
    out["estimator"] = 1
    A, B, L = d.observer.A, d.observer.B, d.observer.L
    for i in range(4):
        for j in range(4):
            out[f"obs_a{i}{j}"] = A[i, j]
    for i in range(4):
        out[f"obs_b{i}"] = B[i]
    for i in range(4):
        for j in range(2):
            out[f"obs_l{i}{j}"] = L[i, j]
    for j in range(2):
        out[f"obs_l4{j}"] = d.observer.L_bias[j]
    out.update(d.start or {})
    return _with_design_id({k: (float(v) if not isinstance(v, int) else v) for k, v in out.items()})


def design_id(values: dict) -> int:
    """The firmware's ``design_id`` for a parameter set: a CRC-16 of the gains and the observer as float32
    (so the same design always has the same id, and a board's id says which design it runs), never 0 (0 is the
    shipped design, on which the firmware refuses ARM: docs/protocol.md, NOT_DESIGNED)."""
    keys = sorted(k for k in values if k.startswith(("k_", "obs_", "kc_", "kw_")))
    blob = b"".join(k.encode() + struct.pack("<f", float(values[k])) for k in keys)
    return binascii.crc_hqx(blob, 0xFFFF) or 1


def _with_design_id(out: dict) -> dict:
    out["design_id"] = design_id(out)
    return out

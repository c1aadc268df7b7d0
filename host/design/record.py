"""The design record: what :func:`host.gains.design` designed and what it checked."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from host import STATE_ORDER
from host.design.observer import Observer
from host.firmware.defs import TICK_S


@dataclass
class Design:
    """A designed controller: state feedback u = -K x and the observer, with what the design checked.

    ``K`` is always a (1, n) array (n = 4 in (x, xdot, theta, thetadot) order, 5 with ``delay``);
    ``observer`` is the firmware's current estimator (:class:`host.design.observer.Observer`), or None.
    """

    model: str
    method: str
    K: np.ndarray  # 1 x n (n = 4, or 5 with delay)
    discrete: bool
    ts: float = TICK_S
    delay: bool = False
    poles_requested: list | None = None
    Q: np.ndarray | None = None
    R: float | None = None
    A: np.ndarray | None = None  # continuous linearisation
    B: np.ndarray | None = None
    Ad: np.ndarray | None = None
    Bd: np.ndarray | None = None
    closed_loop: list = field(default_factory=list)  # the design's own poles (s or z)
    closed_loop_z: list = field(default_factory=list)  # sampled loop at ts, z plane
    observer: Observer | None = None
    u_max: float | None = None  # the actuator limit the design used, in u's unit
    catch: dict | None = None  # the catch law's gains and hand-over settings (None: no catch)
    start: dict | None = None  # the noise design's held and time-varying start (firmware parameters), else None
    actuator: dict | None = None  # the model's [actuator] (kind, full_scale, ...)
    coulomb: float = 0.0  # the model's cart Coulomb friction [N] (force drives)
    saturation: dict | None = None
    controllability: dict | None = None
    observability: dict | None = None
    open_loop: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def state_order(self):
        return list(STATE_ORDER) + (["u_prev"] if self.delay else [])

"""Plant models: TOML files, nonlinear equations of motion, linearisation.

Built-in models live in ``host/model/data/*.toml`` and are selected by name
(``seed000``, ``seed001``, ``seed002``; ``rig`` is an alias of ``seed002``).
A user model is selected by giving a path to a TOML file of the same form.

Two kinds of model:

``cart_pendulum``
    Physical parameters M, m, l, I, b, g (and optional c, coulomb).  The
    nonlinear equations of motion (our convention: theta = 0 upright,
    positive leaning towards +x, u pushes the cart towards +x)::

        (M+m) xdd + m l cos(th) thdd = u - b xd + m l sin(th) thd^2 - Fc sign(xd)
        m l cos(th) xdd + (I + m l^2) thdd = m g l sin(th) - c thd

    are linearised through the symbolic derivation from the Lagrangian
    (host/model/derivation.py: A(x), B(x) evaluated at the point), not typed in by hand;
    :meth:`Model.numeric_jacobian` is the independent numeric check.

Either kind has an ``[actuator]`` table (optional; default a force actuator with the firmware's 30 N full
scale), see :data:`ACTUATOR_KEYS`:

``kind = "force"``
    u is a force [N].  ``full_scale`` the force at DAC code 4095 [N] (the firmware's ``u_full_scale``),
    ``deadband`` the drive's dead zone [N] (it delivers sign(u)(|u| - deadband), nothing below).
``kind = "vfd"`` (``cart_pendulum`` only)
    u is a commanded cart speed [m/s]: the speed follows it with a first-order lag ``tau`` [s], at most
    ``accel_max`` [m/s^2] (the drive's ramp; 0 = none); ``full_scale`` is the speed at DAC code 4095 [m/s].
    ``limits.u_max`` is then a speed too (default: the full scale).  M, b and coulomb do not enter.

``linear``
    A numeric (A, B) in the model's own state order, e.g. seed 001's
    (x, phi, xdot, phidot) with phi = -theta.  It is converted at the edge to
    (x, xdot, theta, thetadot): see :func:`native_to_ours`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from host import STATE_ORDER
from host.firmware.defs import params_by_name
from host.errors import ModelError
from host.model.dynamics import ACTUATOR_KINDS, plant_derivative
from host.model.cache import cart_pendulum_linearisation
from host.model.limits import DEFAULT_LIMITS
from host.model.numbers import finite_number

ANGLE_NAMES = {"theta", "phi"}
RATE_NAMES = {"thetadot", "phidot"}
_ORDER_ALIASES = {
    "x": "x",
    "xdot": "xdot",
    "theta": "theta",
    "phi": "theta",
    "thetadot": "thetadot",
    "phidot": "thetadot",
}

_PHYS_REQUIRED = ("M", "m", "l", "I", "b", "g")
_PHYS_OPTIONAL = {"c": 0.0, "coulomb": 0.0}
# The sensors a model does not describe default to what the firmware is calibrated for.
_SENSOR_DEFAULTS = {name: params_by_name()[name].default for name in ("x_m_per_count", "theta_rad_per_count")}
# theta_noise_std [rad]: the angle's noise beyond quantisation (standard deviation; +-a uniform is a/sqrt(3)),
# what the Kalman observer is designed for (host.gains.design's angle_noise); 0 = quantisation only.
_SENSOR_OPTIONAL = {"theta_noise_std": 0.0}
# [actuator] keys per kind and their defaults (None = required); full_scale maps to the firmware's u_full_scale.
ACTUATOR_KEYS = {
    "force": {"full_scale": params_by_name()["u_full_scale"].default, "deadband": 0.0},
    "vfd": {"full_scale": None, "tau": None, "accel_max": 0.0},
}
ACTUATOR_UNITS = {"force": "N", "vfd": "m/s"}


def default_actuator() -> dict:
    return {"kind": "force", **ACTUATOR_KEYS["force"]}


@dataclass
class Model:
    name: str
    kind: str
    description: str = ""
    params: dict = field(default_factory=dict)
    limits: dict = field(default_factory=lambda: dict(DEFAULT_LIMITS))
    sensors: dict = field(default_factory=lambda: dict(_SENSOR_DEFAULTS))
    actuator: dict = field(default_factory=default_actuator)
    native_order: tuple = STATE_ORDER
    angle_sign: float = 1.0
    A_native: np.ndarray | None = None
    B_native: np.ndarray | None = None
    source: str = ""

    # ---- dynamics -------------------------------------------------------
    def f(self, x, u):
        """Nonlinear state derivative in (x, xdot, theta, thetadot) (:mod:`host.model.dynamics`)."""
        x = np.asarray(x, dtype=float)
        if self.kind == "linear":
            A, B = self.linearise()
            return A @ x + B[:, 0] * float(u)
        return np.array(plant_derivative(self.params, self.actuator, [float(v) for v in x], float(u)))

    def linearise(self, x0=None, u0=0.0, eps=1e-6):
        """(A, B) at (x0, u0) in (x, xdot, theta, thetadot).

        cart_pendulum: the Jacobian of the equations of motion derived from the
        model's Lagrangian (host.model.lagrangian), evaluated at the point (Coulomb
        friction is left out of the linearisation: it is not differentiable at
        rest).  linear: the model's own matrices converted to our order.
        """
        if self.kind == "linear":
            return native_to_ours(self.A_native, self.B_native, self.native_order, self.angle_sign)
        if self.actuator_kind == "vfd":
            return vfd_linearisation(self.params, self.actuator)
        # one path for the physical models: the symbolic A(x), B(x) of the Lagrangian
        # derivation, evaluated at the point; tests pin it to numeric_jacobian below.
        return cart_pendulum_linearisation(self.params, x0, u0)

    def numeric_jacobian(self, x0=None, u0=0.0, eps=1e-6):
        """Central-difference Jacobian of :meth:`f` (Coulomb friction left out)."""
        x0 = np.zeros(4) if x0 is None else np.asarray(x0, dtype=float)
        smooth = Model(
            **{
                **self.__dict__,
                "params": {**self.params, "coulomb": 0.0},
                "actuator": {**self.actuator, "deadband": 0.0, "accel_max": 0.0},
            }
        )
        A = np.zeros((4, 4))
        for j in range(4):
            d = np.zeros(4)
            d[j] = eps
            A[:, j] = (smooth.f(x0 + d, u0) - smooth.f(x0 - d, u0)) / (2 * eps)
        B = ((smooth.f(x0, u0 + eps) - smooth.f(x0, u0 - eps)) / (2 * eps)).reshape(4, 1)
        return A, B

    @property
    def u_max(self) -> float:
        """The actuator limit, in u's unit (:attr:`u_unit`)."""
        return float(self.limits["u_max"])

    @property
    def actuator_kind(self) -> str:
        return self.actuator.get("kind", "force")

    @property
    def u_unit(self) -> str:
        """u's unit: 'N' for a force actuator, 'm/s' for a VFD (a speed command)."""
        return ACTUATOR_UNITS[self.actuator_kind]

    def effective_length(self) -> float | None:
        """(I + m l^2)/(m l): length of the equivalent point pendulum."""
        if self.kind != "cart_pendulum":
            return None
        p = self.params
        return (p["I"] + p["m"] * p["l"] ** 2) / (p["m"] * p["l"])


def vfd_linearisation(params: dict, actuator: dict):
    """(A, B) at upright for a VFD: xdd = (u - xdot)/tau, and the pendulum's equation for that xdd.

    With J = I + m l^2:  thdd = (m g l theta - c thetadot - m l xdd) / J, i.e.
    L thdd = g theta - xdd - (c / (m l)) thetadot with L = J / (m l).  The drive's ramp is left out (not
    differentiable); tests pin this to :meth:`Model.numeric_jacobian`.
    """
    p, tau = params, float(actuator["tau"])
    J, ml = p["I"] + p["m"] * p["l"] ** 2, p["m"] * p["l"]
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [0.0, -1.0 / tau, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, ml / (J * tau), ml * p["g"] / J, -p.get("c", 0.0) / J],
        ]
    )
    B = np.array([[0.0], [1.0 / tau], [0.0], [-ml / (J * tau)]])
    return A, B


# ---- state-order conversion at the edge ----------------------------------
def order_transform(native_order, angle_sign=1.0) -> np.ndarray:
    """T such that x_ours = T @ x_native."""
    names = [_ORDER_ALIASES.get(n) for n in native_order]
    if None in names or sorted(names) != sorted(STATE_ORDER):
        raise ModelError(
            f"state_order {list(native_order)} must be a permutation of x, xdot, theta (or phi), thetadot (or phidot)"
        )
    T = np.zeros((4, 4))
    for j, n in enumerate(names):
        i = STATE_ORDER.index(n)
        T[i, j] = angle_sign if n in ("theta", "thetadot") else 1.0
    return T


def native_to_ours(A, B, native_order, angle_sign=1.0):
    T = order_transform(native_order, angle_sign)
    Ti = np.linalg.inv(T)
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(4, 1)
    return T @ A @ Ti, T @ B


def gain_to_native(K, native_order, angle_sign=1.0):
    """K in our order -> K in the model's native order (u = -K_native x_native)."""
    return np.asarray(K, dtype=float).reshape(1, 4) @ order_transform(native_order, angle_sign)


def gain_from_native(K_native, native_order, angle_sign=1.0):
    T = order_transform(native_order, angle_sign)
    return np.asarray(K_native, dtype=float).reshape(1, 4) @ np.linalg.inv(T)


# ---- loading and validation ------------------------------------------------


def _number(section: str, key: str, value) -> float:
    return finite_number(value, f"model {section}.{key}", ModelError)


def model_from_dict(data: dict, source: str = "") -> Model:
    where = source or "model"
    meta = data.get("model")
    if not isinstance(meta, dict):
        raise ModelError(f"{where}: missing [model] table")
    name = str(meta.get("name") or Path(source).stem or "user")
    kind = meta.get("kind")
    if kind not in ("cart_pendulum", "linear"):
        raise ModelError(f"{where}: [model] kind must be 'cart_pendulum' or 'linear', got {kind!r}")
    limits = dict(DEFAULT_LIMITS)
    for k, v in data.get("limits", {}).items():
        if k not in DEFAULT_LIMITS:
            raise ModelError(f"{where}: unknown key limits.{k} (known: {', '.join(DEFAULT_LIMITS)})")
        limits[k] = _number("limits", k, v)
        if limits[k] <= 0:
            raise ModelError(f"{where}: limits.{k} must be positive, got {v}")
    sensors = {**_SENSOR_DEFAULTS, **_SENSOR_OPTIONAL}
    for k, v in data.get("sensors", {}).items():
        if k not in sensors:
            raise ModelError(f"{where}: unknown key sensors.{k} (known: {', '.join(sensors)})")
        sensors[k] = _number("sensors", k, v)
        if sensors[k] < 0 or (sensors[k] == 0 and k in _SENSOR_DEFAULTS):
            raise ModelError(
                f"{where}: sensors.{k} must be positive{' or 0' if k in _SENSOR_OPTIONAL else ''}, got {v}"
            )
    actuator = _actuator(data.get("actuator", {}), kind, where)
    if actuator["kind"] == "vfd" and "u_max" not in data.get("limits", {}):
        limits["u_max"] = actuator["full_scale"]
    if limits["u_max"] > actuator["full_scale"] * (1 + 1e-9):
        raise ModelError(
            f"{where}: limits.u_max ({limits['u_max']:g}) exceeds actuator.full_scale "
            f"({actuator['full_scale']:g} {ACTUATOR_UNITS[actuator['kind']]}, DAC code 4095): "
            "lower u_max or state the actuator's full scale"
        )
    model = Model(
        name=name,
        kind=kind,
        description=str(meta.get("description", "")),
        limits=limits,
        sensors=sensors,
        actuator=actuator,
        source=source,
    )
    if kind == "cart_pendulum":
        raw = data.get("parameters")
        if not isinstance(raw, dict):
            raise ModelError(f"{where}: missing [parameters] table")
        params = {}
        for k, v in raw.items():
            if k not in _PHYS_REQUIRED and k not in _PHYS_OPTIONAL:
                raise ModelError(
                    f"{where}: unknown parameter {k!r} (known: {', '.join(_PHYS_REQUIRED + tuple(_PHYS_OPTIONAL))})"
                )
            params[k] = _number("parameters", k, v)
        missing = [k for k in _PHYS_REQUIRED if k not in params]
        if missing:
            raise ModelError(f"{where}: missing parameter(s) {', '.join(missing)}")
        for k, d in _PHYS_OPTIONAL.items():
            params.setdefault(k, d)
        for k in ("M", "m", "l", "g"):
            if params[k] <= 0:
                raise ModelError(f"{where}: parameter {k} must be positive, got {params[k]}")
        for k in ("I", "b", "c", "coulomb"):
            if params[k] < 0:
                raise ModelError(f"{where}: parameter {k} must not be negative, got {params[k]}")
        model.params = params
    else:
        lin = data.get("linear")
        if not isinstance(lin, dict) or "A" not in lin or "B" not in lin:
            raise ModelError(f"{where}: a linear model needs [linear] A (4x4) and B (4)")
        try:
            A = np.array(lin["A"], dtype=float)
            B = np.array(lin["B"], dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ModelError(f"{where}: linear.A and linear.B must be numeric arrays") from None
        if A.shape != (4, 4) or B.shape != (4,):
            raise ModelError(f"{where}: linear.A must be 4x4 and linear.B 4 long, got {A.shape} and {B.shape}")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise ModelError(f"{where}: linear.A and linear.B must be finite")
        model.native_order = tuple(meta.get("state_order", STATE_ORDER))
        model.angle_sign = _number("model", "angle_sign", meta.get("angle_sign", 1.0))
        if model.angle_sign not in (1.0, -1.0):
            raise ModelError(f"{where}: model.angle_sign must be 1 or -1")
        order_transform(model.native_order, model.angle_sign)  # validates
        model.A_native, model.B_native = A, B.reshape(4, 1)
        model.params = dict(data.get("table", {}))
    return model


def _actuator(raw, kind: str, where: str) -> dict:
    """The [actuator] table, validated, with its defaults filled in."""
    if not isinstance(raw, dict):
        raise ModelError(f"{where}: [actuator] must be a table")
    akind = raw.get("kind", "force")
    if akind not in ACTUATOR_KINDS:
        raise ModelError(f"{where}: actuator.kind must be one of {', '.join(ACTUATOR_KINDS)}, got {akind!r}")
    if akind == "vfd" and kind != "cart_pendulum":
        raise ModelError(f"{where}: a vfd actuator needs a cart_pendulum model (physical parameters)")
    keys = ACTUATOR_KEYS[akind]
    out = {"kind": akind}
    for k, v in raw.items():
        if k == "kind":
            continue
        if k not in keys:
            raise ModelError(f"{where}: unknown key actuator.{k} for kind {akind} (known: {', '.join(keys)})")
        out[k] = _number("actuator", k, v)
    for k, default in keys.items():
        if k not in out:
            if default is None:
                raise ModelError(f"{where}: a {akind} actuator needs actuator.{k}")
            out[k] = float(default)
    for k in ("full_scale", "tau"):
        if k in out and not out[k] > 0:
            raise ModelError(f"{where}: actuator.{k} must be positive, got {out[k]:g}")
    for k in ("deadband", "accel_max"):
        if k in out and out[k] < 0:
            raise ModelError(f"{where}: actuator.{k} must not be negative, got {out[k]:g}")
    return out


# ---- structural checks -----------------------------------------------------
def ctrb(A, B) -> np.ndarray:
    n = A.shape[0]
    cols = [B]
    for _ in range(n - 1):
        cols.append(A @ cols[-1])
    return np.hstack(cols)


def obsv(A, C) -> np.ndarray:
    n = A.shape[0]
    rows = [C]
    for _ in range(n - 1):
        rows.append(rows[-1] @ A)
    return np.vstack(rows)


def rank_report(M, tol_rel=1e-9) -> dict:
    s = np.linalg.svd(M, compute_uv=False)
    tol = tol_rel * (s[0] if s.size and s[0] > 0 else 1.0)
    return {
        "rank": int(np.sum(s > tol)),
        "n": int(M.shape[0] if M.shape[0] <= M.shape[1] else M.shape[1]),
        "condition": float(s[0] / s[-1]) if s[-1] > 0 else float("inf"),
        "singular_values": [float(v) for v in s],
    }


MEAS_C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])


# ---- writing a model file ------------------------------------------------------------
def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(float(v)) if isinstance(v, float) else str(v)


def model_to_toml(model: Model, comments: dict | None = None, header: str = "") -> str:
    """A ``cart_pendulum`` model as the TOML text :func:`model_from_dict` reads back (round trip).

    ``comments`` maps ``"section.key"`` to a trailing comment (e.g. an estimate's uncertainty); ``header`` is
    put first as comment lines.
    """
    if model.kind != "cart_pendulum":
        raise ModelError(f"model {model.name!r} is {model.kind}: only cart_pendulum models are written")
    comments = comments or {}
    lines = [f"# {ln}" if ln else "#" for ln in header.splitlines()]

    def table(name, items):
        lines.append(f"\n[{name}]")
        for k, v in items.items():
            c = comments.get(f"{name}.{k}")
            lines.append(f"{k} = {_toml_value(v)}" + (f"  # {c}" if c else ""))

    table("model", {"name": model.name, "kind": model.kind, "description": model.description})
    table("parameters", {k: model.params[k] for k in _PHYS_REQUIRED + tuple(_PHYS_OPTIONAL)})
    table("actuator", model.actuator)
    table("limits", model.limits)
    table("sensors", model.sensors)
    return "\n".join(lines).lstrip("\n") + "\n"

"""From fitted experiments to a model file that ``pendulum gains`` and ``pendulum sim`` accept.

What the experiments determine, and what they cannot:

* a fall gives the equivalent point pendulum L = (I + m l^2)/(m l) and the pivot damping c/(I + m l^2); not m,
  l and I separately.  The design needs only L and the coupling m l/(M + m) (how much the pendulum pushes
  back on the cart), which for a light pendulum on a heavy cart hardly matters: m and l are kept from the
  base model and I is chosen so that L is the measured one (I = m l (L - l); when L < l, l := L, m := m l/L,
  I = 0, keeping m l);
* an excitation of a force actuator gives accelerations: full-scale force, friction and dead band per unit
  of the moving mass M + m.  Newtons need that mass, which is taken from the base model (weigh the cart and
  pendulum and put it in the base model's M and m).  The designed controller does not depend on it: a wrong
  mass scales the full-scale force, the friction and u alike, and the firmware's u_full_scale with them;
* an excitation of a VFD gives the full-scale speed, the lag and the ramp directly (no mass enters).
"""

from __future__ import annotations

import copy

from host.identify.fit import FitResult
from host.model.plant import Model


def identified_model(
    base: Model,
    pendulum: FitResult | None,
    actuator: FitResult | None,
    kind: str,
    name: str = "identified",
    sensors: dict | None = None,
    moving_mass: float | None = None,
) -> tuple[Model, dict, list[str]]:
    """The base model with what the fits determined put in.

    Parameters
    ----------
    base : Model
        A ``cart_pendulum`` model: g, and what the experiments cannot determine (M, m, l), come from it.
    pendulum : FitResult or None
        :func:`host.identify.fit.fit_fall`'s result (None: the base's pendulum is kept).
    actuator : FitResult or None
        :func:`host.identify.fit.fit_force` or :func:`host.identify.fit.fit_vfd` (None: the base's actuator).
    kind : {'force', 'vfd'}
        The actuator kind the model gets.
    name : str
        The new model's name.
    sensors : dict, optional
        The calibration in effect when the logs were taken (x_m_per_count, theta_rad_per_count).
    moving_mass : float, optional
        The mass the drive accelerates, cart and pendulum [kg], weighed by the user (``--cart-mass``): the
        newtons of a force drive's full scale, friction and dead band. Without it the base model's M + m is
        used and the newtons are only as right as that (the design does not depend on them).

    Returns
    -------
    model : Model
    comments : dict
        ``"section.key"`` -> where the value came from (for :func:`host.model.plant.model_to_toml`).
    notes : list of str
        What was kept from the base and why.
    """
    m = copy.deepcopy(base)
    m.name, m.source = name, ""
    p = m.params
    comments: dict = {}
    notes: list[str] = []
    if sensors:
        m.sensors.update({k: float(v) for k, v in sensors.items() if k in m.sensors})
    if pendulum is not None and pendulum.estimates["L"].determined:
        L = pendulum.estimates["L"].value
        ml = p["m"] * p["l"]
        if L >= p["l"]:
            p["I"] = ml * (L - p["l"])
        else:
            p["l"], p["m"], p["I"] = L, ml / L, 0.0
            notes.append(f"L = {L:.4g} m is shorter than the base's l: l := L, m := m l / L (m l kept), I = 0")
        comments["parameters.I"] = f"from L = {L:.5g} m (fall tests) with the base's m l = {ml:.5g} kg m"
        z = pendulum.estimates["zeta"]
        J = p["I"] + p["m"] * p["l"] ** 2
        p["c"] = max(0.0, (z.value or 0.0) * J)
        comments["parameters.c"] = (
            f"pivot damping {z.value:.3g} 1/s x (I + m l^2)" if z.determined else "not determined by the fall tests: 0"
        )
        notes.append(
            f"m = {p['m']:g} kg and l = {p['l']:g} m are the base model's: a fall determines only L "
            "(and the design needs only L and m l / (M + m))"
        )
    if moving_mass is not None:
        if not moving_mass > p["m"]:
            raise ValueError(f"the moving mass {moving_mass:g} kg must exceed the pendulum's m = {p['m']:g} kg")
        p["M"] = moving_mass - p["m"]
        comments["parameters.M"] = f"the moving mass {moving_mass:g} kg given (--cart-mass) less m"
    mass = p["M"] + p["m"]
    if actuator is not None and actuator.what == "force":
        e = actuator.estimates
        a = e["accel_full_scale"].value
        full = a * mass
        m.actuator = {"kind": "force", "full_scale": full, "deadband": (e["deadband"].value or 0.0) * full}
        if e["viscous"].determined:
            p["b"] = e["viscous"].value * mass
        if e["coulomb"].determined:
            p["coulomb"] = e["coulomb"].value * mass
        for key, est, scale in (("parameters.b", e["viscous"], mass), ("parameters.coulomb", e["coulomb"], mass)):
            comments[key] = "identified, x (M + m)" if est.determined else "not determined: the base model's"
        comments["actuator.full_scale"] = f"identified {a:.5g} m/s^2 at full scale x (M + m) = {mass:.5g} kg"
        comments["actuator.deadband"] = "identified" if e["deadband"].determined else "not determined: 0"
        if moving_mass is None:
            notes.append(
                f"newtons from accelerations with M + m = {mass:g} kg of the base model, an assumption: "
                f"the full-scale acceleration {a:.4g} m/s^2 is what was measured; give the weighed mass "
                "(--cart-mass) for newtons; the controller does not depend on it"
            )
        else:
            notes.append(f"newtons from accelerations with the moving mass {mass:g} kg given")
        m.limits["u_max"] = min(m.limits["u_max"], full) if base.actuator_kind == "force" else full
    elif actuator is not None and actuator.what == "vfd":
        e = actuator.estimates
        m.actuator = {
            "kind": "vfd",
            "full_scale": e["full_scale"].value,
            "tau": e["tau"].value,
            "accel_max": e["accel_max"].value if e["accel_max"].determined else 0.0,
        }
        comments["actuator.full_scale"] = "identified: cart speed at DAC code 4095"
        comments["actuator.tau"] = "identified: the speed's first-order lag"
        comments["actuator.accel_max"] = (
            "identified: the drive's ramp" if e["accel_max"].determined else "not determined (never reached): none"
        )
        m.limits["u_max"] = e["full_scale"].value
        comments["limits.u_max"] = "m/s: the full-scale speed"
        notes.append("vfd: M, b and coulomb do not enter the model (the drive imposes the cart's speed)")
    elif kind != base.actuator_kind:
        raise ValueError(f"actuator kind {kind} asked but no excitation fitted")
    return m, comments, notes

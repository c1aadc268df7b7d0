"""Parameter overrides of a model spec (``--set NAME=VALUE`` of ``pendulum derive`` / ``pendulum analyze``)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import replace
from typing import TYPE_CHECKING

from host.errors import UserError

if TYPE_CHECKING:
    from host.model.lagrangian import LagrangianSpec


def with_overrides(spec: LagrangianSpec, items: Iterable[str]) -> LagrangianSpec:
    """The spec with some parameter values replaced.

    Parameters
    ----------
    spec : LagrangianSpec
        The model, e.g. from :func:`host.model.catalog.load_spec`.
    items : iterable of str
        ``"NAME=VALUE"`` strings; NAME must be one of the spec's parameters, VALUE a finite number.

    Returns
    -------
    LagrangianSpec
        ``spec`` itself when ``items`` is empty, else a copy with the values replaced.

    Raises
    ------
    UserError
        An item is not NAME=VALUE, names no parameter, or its value is not a finite number
        (the message names ``--set``).
    """
    items = list(items)
    if not items:
        return spec
    params = dict(spec.parameters)
    for it in items:
        if "=" not in it:
            raise UserError(f"--set: expected NAME=VALUE, got {it!r}")
        k, v = (t.strip() for t in it.split("=", 1))
        if k not in params:
            raise UserError(f"--set: {k!r} is not a parameter of {spec.name} ({', '.join(params)})")
        try:
            params[k] = float(v)
        except ValueError:
            raise UserError(f"--set {k}: {v!r} is not a number") from None
        if not math.isfinite(params[k]):
            raise UserError(f"--set {k}: must be finite")
    return replace(spec, parameters=tuple(params.items()))

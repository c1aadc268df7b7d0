"""Equations of motion from a Lagrangian, symbolically (sympy): the public names of the modules that do it.

What seed 000 (Camusso & Cardona) does in Maple V, for any model that states its kinetic energy T, potential
energy V and generalised non-conservative forces Q (which may contain the input ``u`` and the velocities),
one job a module (lowest first):

* :mod:`host.model.model_file`  the restricted expression parser and the schema of a Lagrangian model
  (:class:`LagrangianSpec`, :func:`spec_from_dict`; :func:`cart_pendulum_spec` writes the built-in
  ``cart_pendulum`` models' T, V, Q from their physical parameters);
* :mod:`host.model.derivation`  Lagrange's equations, the mass/stiffness/damping matrices, f(x), the
  Jacobians A(x, u), B(x, u) (:func:`derive`, :class:`Derivation`) and the gain-symbol closed loop
  (:func:`with_symbolic_feedback`);
* :mod:`host.model.equilibria`  the equilibria for a constant input and their classification
  (:func:`find_equilibria`, :func:`classify_equilibrium`, :func:`closed_loop_equilibria`);
* :mod:`host.model.cache`  the cart-pendulum's A(x), B(x) as NumPy functions kept on disk
  (:func:`cart_pendulum_linearisation`).

Sources of a Lagrangian (:func:`host.model.catalog.load_spec`): a built-in ``cart_pendulum`` model (seed000,
seed002), a built-in Lagrangian file in ``host/model/data/lagrangian/`` (seed001: the Feedback pendulum of
Murueta-Fortiz et al. from the manufacturer's table), or a user TOML file with ``kind = "lagrangian"`` (schema in
docs/modelling.md).
"""

from host.model.cache import cart_pendulum_linearisation
from host.model.derivation import (
    Derivation,
    cart_pendulum_derivation,
    derive,
    gain_symbols,
    simplify,
    simplify_light,
    with_symbolic_feedback,
)
from host.model.equilibria import classify, classify_equilibrium, closed_loop_equilibria, find_equilibria
from host.model.model_file import (
    FUNCTIONS,
    MAX_EXPR_LEN,
    LagrangianSpec,
    cart_pendulum_spec,
    parse_expression,
    spec_from_dict,
)

__all__ = [
    "FUNCTIONS",
    "MAX_EXPR_LEN",
    "LagrangianSpec",
    "cart_pendulum_spec",
    "parse_expression",
    "spec_from_dict",
    "Derivation",
    "cart_pendulum_derivation",
    "derive",
    "gain_symbols",
    "simplify",
    "simplify_light",
    "with_symbolic_feedback",
    "classify",
    "classify_equilibrium",
    "closed_loop_equilibria",
    "find_equilibria",
    "cart_pendulum_linearisation",
]

"""The derivation: Lagrange's equations of a :class:`~host.model.model_file.LagrangianSpec`, symbolically
(sympy), as seed 000 (Camusso & Cardona) does in Maple V.

* Lagrange's equations  d/dt(dL/dqdot_k) - dL/dq_k = Q_k   (seed 000 eq. 4-6);
* the "inertial forces" Finer_k = d/dt(dL/dqdot_k) - dL/dq_k - Q_k  (eq. 10) and
  the mass, stiffness and damping matrices as their derivatives with respect to
  the accelerations, coordinates and velocities (eqs. 7-9);
* the accelerations qddot = -M^-1 Finer|qddot=0;
* the first-order form xdot = f(x, u) (eq. 13) with the state interleaved as
  (q1, q1dot, q2, q2dot, ...) -- for the cart-pendulum exactly the project's
  (x, xdot, theta, thetadot);
* the Jacobians A(x, u) = df/dx, B(x, u) = df/du (eq. 14) and the linearisation at any point;
* the input replaced by u = -K x with gain symbols (:func:`with_symbolic_feedback`, seed 000's Fnc).

Derivations are cached (the symbolic work is done once per structure, with the
parameters kept symbolic; numbers enter through lambdified functions).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from host.errors import DeriveError
from host.model.model_file import (
    LagrangianSpec,
    cart_pendulum_spec,
    lazy_sympy,
    parse_structure,
    spec_symbols,
    structure,
)


@dataclass
class Derivation:
    """Everything :func:`derive` derived for a spec (sympy objects: ``Any`` to the type checker)."""

    spec: LagrangianSpec
    symbols: dict
    q: list
    qd: list
    qdd: list
    u: Any
    param_symbols: list
    T: Any
    V: Any
    L: Any
    Q: list
    ddt_dL_dqd: Any  # Matrix, seed 000 eq. 5
    minus_dL_dq: Any  # Matrix, eq. 6
    finer: Any  # Matrix, inertial forces (eq. 10): Lagrange's equations are finer = 0
    mass: Any  # eq. 9
    stiffness: Any  # eq. 7
    damping: Any  # eq. 8
    accelerations: Any  # Matrix qddot(q, qdot, u)
    state: list
    f: Any  # Matrix f(x, u), eq. 13
    A: Any  # Matrix df/dx, eq. 14
    B: Any  # Matrix df/du
    zero_params: frozenset = frozenset()
    _num: dict = field(default_factory=dict)

    # -- numeric evaluation --------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.state)

    def param_values(self, values: dict | None = None) -> list[float]:
        if values is None:
            if "_p" not in self._num:
                self._num["_p"] = [float(self.spec.params[str(s)]) for s in self.param_symbols]
            return self._num["_p"]
        vals = {**self.spec.params, **values}
        return [float(vals[str(s)]) for s in self.param_symbols]

    def _fn(self, key):
        if key not in self._num:
            sp = lazy_sympy()
            expr = {"f": self.f, "A": self.A, "B": self.B, "E": self.T + self.V}[key]
            args = [self.state, self.u, self.param_symbols]
            if key == "E":
                self._num[key] = sp.lambdify(args, expr, modules="numpy")
            else:
                flat = list(expr)
                fn = sp.lambdify(args, flat, modules="numpy", cse=True)
                shape = expr.shape
                self._num[key] = (fn, shape)
        return self._num[key]

    def _eval(self, key, x, u, p):
        fn, shape = self._fn(key)
        x = np.asarray(x, float)
        out = fn(list(x), u, p)
        return out, shape

    def f_num(self, x, u=0.0, params=None) -> np.ndarray:
        out, _ = self._eval("f", x, float(u), self.param_values(params))
        return np.array(out, dtype=float).reshape(-1)

    def A_num(self, x, u=0.0, params=None) -> np.ndarray:
        out, shape = self._eval("A", x, float(u), self.param_values(params))
        return np.array(out, dtype=float).reshape(shape)

    def B_num(self, x, u=0.0, params=None) -> np.ndarray:
        out, shape = self._eval("B", x, float(u), self.param_values(params))
        return np.array(out, dtype=float).reshape(shape)

    def f_batch(self, X, U, params=None) -> np.ndarray:
        """f for N states at once: X (N, n), U (N,) -> (N, n)."""
        X = np.asarray(X, float)
        U = np.broadcast_to(np.asarray(U, float), (X.shape[0],))
        fn, _ = self._fn("f")
        out = fn(list(X.T), U, self.param_values(params))
        return np.stack([np.broadcast_to(np.asarray(v, float), U.shape) for v in out], axis=1)

    def A_batch(self, X, U, params=None) -> np.ndarray:
        """A(x, u) for N states: (N, n, n)."""
        X = np.asarray(X, float)
        U = np.broadcast_to(np.asarray(U, float), (X.shape[0],))
        fn, shape = self._fn("A")
        out = fn(list(X.T), U, self.param_values(params))
        arr = np.stack([np.broadcast_to(np.asarray(v, float), U.shape) for v in out], axis=1)
        return arr.reshape((X.shape[0],) + tuple(shape))

    def B_batch(self, X, U, params=None) -> np.ndarray:
        X = np.asarray(X, float)
        U = np.broadcast_to(np.asarray(U, float), (X.shape[0],))
        fn, shape = self._fn("B")
        out = fn(list(X.T), U, self.param_values(params))
        arr = np.stack([np.broadcast_to(np.asarray(v, float), U.shape) for v in out], axis=1)
        return arr.reshape((X.shape[0],) + tuple(shape))

    def energy(self, x, params=None) -> float:
        return float(self._fn("E")(list(np.asarray(x, float)), 0.0, self.param_values(params)))

    def linearise(self, x0=None, u0=0.0, params=None):
        x0 = np.zeros(self.n) if x0 is None else np.asarray(x0, float)
        return self.A_num(x0, u0, params), self.B_num(x0, u0, params)

    # -- symbolic ----------------------------------------------------------------------
    def subs_point(self, point: dict | None = None, u0=0):
        """Substitution dict for a state point given by name (missing states: 0)."""
        point = point or {}
        sub = {s: point.get(str(s), 0) for s in self.state}
        sub[self.u] = u0
        return sub

    def linearise_symbolic(self, point: dict | None = None, u0=0, numeric=False):
        sub = self.subs_point(point, u0)
        A = self.A.subs(sub)
        B = self.B.subs(sub)
        if numeric:
            vals = self.numeric_subs()
            A, B = A.subs(vals), B.subs(vals)
        return A.applyfunc(simplify), B.applyfunc(simplify)

    def numeric_subs(self) -> dict:
        return {s: self.spec.params[str(s)] for s in self.param_symbols}


def simplify(e):
    """Display simplification: cheap first, full simplify only for small expressions."""
    sp = lazy_sympy()
    if e == 0:
        return e
    # sign(.) would come back as a Piecewise: keep it as an opaque symbol meanwhile
    signs = {a: sp.Dummy(f"sgn{i}", real=True) for i, a in enumerate(e.atoms(sp.sign))}
    if signs:
        return simplify(e.xreplace(signs)).xreplace({v: k for k, v in signs.items()})
    e = sp.cancel(sp.together(e))
    if sp.count_ops(e) < 250:
        try:
            e = sp.simplify(e)
        except Exception:  # pragma: no cover - sympy internals
            pass
    return e


def simplify_light(e):
    """cancel/together with sign(.) kept opaque (no Piecewise)."""
    sp = lazy_sympy()
    signs = {a: sp.Dummy(f"sgn{i}", real=True) for i, a in enumerate(e.atoms(sp.sign))}
    e = sp.cancel(sp.together(e.xreplace(signs)))
    return e.xreplace({v: k for k, v in signs.items()})


def _ddt(expr, q, qd, qdd):
    """Total time derivative along (q, qdot, qddot)."""
    sp = lazy_sympy()
    return sp.expand(sum(sp.diff(expr, a) * b for a, b in zip(q + qd, qd + qdd)))


def _kill_delta(e):
    sp = lazy_sympy()
    return e.replace(lambda a: isinstance(a, sp.DiracDelta), lambda a: sp.Integer(0))


@functools.lru_cache(maxsize=64)
def _derive_cached(key: tuple):
    sp = lazy_sympy()
    coords, _T, _V, _forces, pnames, inp, zero = key
    spec_shell = LagrangianSpec(
        name="", coordinates=coords, T=_T, V=_V, forces=_forces, parameters=tuple((k, 0.0) for k in pnames), input=inp
    )
    syms = spec_symbols(spec_shell)
    T, V, Q = parse_structure(key[:-1] + (frozenset(),))
    zsub = {syms[k]: 0 for k in zero}
    T, V = T.subs(zsub), V.subs(zsub)
    Q = [qq.subs(zsub) for qq in Q]
    q = [syms[c] for c in coords]
    qd = [syms[c + "dot"] for c in coords]
    qdd = [syms[c + "ddot"] for c in coords]
    u = syms[inp]
    L = T - V
    n = len(q)
    ddt = sp.Matrix([_ddt(sp.diff(L, qd[k]), q, qd, qdd) for k in range(n)])
    mdq = sp.Matrix([sp.expand(-sp.diff(L, q[k])) for k in range(n)])
    finer = sp.Matrix([sp.expand(ddt[k] + mdq[k] - Q[k]) for k in range(n)])
    mass = sp.Matrix(n, n, lambda i, j: sp.simplify(sp.diff(finer[i], qdd[j])))
    stiff = sp.Matrix(n, n, lambda i, j: _kill_delta(sp.diff(finer[i], q[j])))
    damp = sp.Matrix(n, n, lambda i, j: _kill_delta(sp.diff(finer[i], qd[j])))
    if any(m.has(*qdd) for m in mass):
        raise DeriveError("the equations are not linear in the accelerations (T must be quadratic in the velocities)")
    rest = finer.subs({a: 0 for a in qdd})
    if mass.det() == 0:
        raise DeriveError("the mass matrix is singular: T does not involve every velocity")
    if n <= 2:
        acc = (mass.adjugate() * (-rest)) / mass.det()
    else:
        acc = mass.LUsolve(-rest)
    acc = acc.applyfunc(lambda e: simplify_light(e))
    state = []
    fl = []
    for k in range(n):
        state += [q[k], qd[k]]
        fl += [qd[k], acc[k]]
    f = sp.Matrix(fl)
    A = f.jacobian(state).applyfunc(_kill_delta)
    B = f.jacobian([u]).applyfunc(_kill_delta)
    psyms = [syms[k] for k in pnames]
    return dict(
        symbols=syms,
        q=q,
        qd=qd,
        qdd=qdd,
        u=u,
        param_symbols=psyms,
        T=T,
        V=V,
        L=L,
        Q=Q,
        ddt_dL_dqd=ddt,
        minus_dL_dq=mdq,
        finer=finer,
        mass=mass,
        stiffness=stiff,
        damping=damp,
        accelerations=acc,
        state=state,
        f=f,
        A=A,
        B=B,
    )


_DERIVATIONS: dict = {}


def derive(spec: LagrangianSpec, drop_zero: bool = False) -> Derivation:
    """Derive everything for ``spec``.

    drop_zero: substitute parameters whose value is 0 before deriving (the
    symbolic output then reads like the paper's; e.g. seed 000 has I = b = 0).
    The numeric functions take all parameter values either way.
    """
    zero = (
        frozenset(k for k, v in spec.parameters if v == 0.0 and k not in spec.keep_symbolic)
        if drop_zero
        else frozenset()
    )
    key = (structure(spec, zero), spec)
    if key not in _DERIVATIONS:
        d = _derive_cached(structure(spec, zero))
        _DERIVATIONS[key] = Derivation(spec=spec, zero_params=zero, **d)
    return _DERIVATIONS[key]


def with_symbolic_feedback(spec: LagrangianSpec) -> LagrangianSpec:
    """Replace the input by u = -(K_<state> * state + ...) with gain symbols (seed 000's Fnc).

    The gains become parameters so they show in the stiffness and damping
    matrices as in seed 000 eqs. 7-8.  Their stored value (0) is a
    placeholder, not a design: numbers evaluated with it are the open loop's;
    use :func:`gain_symbols` and :func:`host.model.equilibria.closed_loop_equilibria`, which keep
    the gains symbolic.
    """
    names = [f"K_{s}" for s in spec.state_names]
    fb = "(-(" + " + ".join(f"{k}*{s}" for k, s in zip(names, spec.state_names)) + "))"
    pat = re.compile(rf"\b{re.escape(spec.input)}\b")
    forces = tuple((c, pat.sub(fb, e)) for c, e in spec.forces)
    return LagrangianSpec(
        **{
            **spec.__dict__,
            "forces": forces,
            "parameters": spec.parameters + tuple((k, 0.0) for k in names),
            "keep_symbolic": spec.keep_symbolic + tuple(names),
        }
    )


def gain_symbols(spec: LagrangianSpec) -> list[str]:
    """The gain names :func:`with_symbolic_feedback` added (empty for an open-loop spec)."""
    return [k for k in spec.keep_symbolic if k in {f"K_{s}" for s in spec.state_names}]


# ---- the project's models ---------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _cart_pendulum_derivation() -> Derivation:
    return derive(cart_pendulum_spec({}))


def cart_pendulum_derivation() -> Derivation:
    """The generic cart-pendulum derivation (all parameters symbolic), cached."""
    return _cart_pendulum_derivation()

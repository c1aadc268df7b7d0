"""Equations of motion from a Lagrangian, symbolically (sympy).

What seed 000 (Camusso & Cardona) does in Maple V, for any model that states
its kinetic energy T, potential energy V and generalised non-conservative
forces Q (which may contain the input ``u`` and the velocities):

* Lagrange's equations  d/dt(dL/dqdot_k) - dL/dq_k = Q_k   (seed 000 eq. 4-6);
* the "inertial forces" Finer_k = d/dt(dL/dqdot_k) - dL/dq_k - Q_k  (eq. 10) and
  the mass, stiffness and damping matrices as their derivatives with respect to
  the accelerations, coordinates and velocities (eqs. 7-9);
* the accelerations qddot = -M^-1 Finer|qddot=0;
* the first-order form xdot = f(x, u) (eq. 13) with the state interleaved as
  (q1, q1dot, q2, q2dot, ...) -- for the cart-pendulum exactly the project's
  (x, xdot, theta, thetadot);
* the Jacobians A(x, u) = df/dx, B(x, u) = df/du (eq. 14), the linearisation at
  any point, and the equilibria for a constant input.

Sources of a Lagrangian (:func:`load_spec`):

* a built-in ``cart_pendulum`` model (seed000, seed002): T, V, Q are written
  from its physical parameters by :func:`cart_pendulum_spec`;
* a built-in Lagrangian file in ``host/model/data/lagrangian/`` (seed001: the
  Feedback pendulum of Murueta-Fortiz et al. from the manufacturer's table);
* a user TOML file with ``kind = "lagrangian"`` (schema in docs/modelling.md).

User expressions are parsed by sympy's ``parse_expr`` in a closed namespace:
the text is tokenised first and every name must be a declared symbol or one of
:data:`FUNCTIONS`; nothing else reaches Python's eval.

Derivations are cached (the symbolic work is done once per structure, with the
parameters kept symbolic; numbers enter through lambdified functions).
"""
from __future__ import annotations

import functools
import io
import math
import os
import re
import tokenize
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from host.model.limits import DEFAULT_LIMITS
from host.model.numbers import finite_number
from host.errors import DeriveError

MAX_EXPR_LEN = 4000



def _sp():
    import sympy
    return sympy


# ---- restricted parsing ------------------------------------------------------------
def _functions():
    sp = _sp()
    return {
        "sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "asin": sp.asin, "acos": sp.acos,
        "atan": sp.atan, "atan2": sp.atan2, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh,
        "exp": sp.exp, "log": sp.log, "sqrt": sp.sqrt, "Abs": sp.Abs, "abs": sp.Abs,
        "sign": sp.sign, "pi": sp.pi,
    }


FUNCTIONS = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh",
             "exp", "log", "sqrt", "Abs", "abs", "sign", "pi")
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_ALLOWED_CHARS = re.compile(r"^[A-Za-z0-9_ \t+\-*/^().,]*$")


def parse_expression(text, symbols: dict, where: str):
    """Parse ``text`` with only ``symbols`` (name -> Symbol) and :data:`FUNCTIONS`.

    Raises DeriveError naming ``where`` for anything else: unknown names,
    attribute access, keywords, strings, syntax errors.
    """
    sp = _sp()
    from sympy.parsing.sympy_parser import (convert_xor, implicit_multiplication_application,
                                            parse_expr, standard_transformations)
    del implicit_multiplication_application  # explicit '*' only: 'ml' is one name, not m*l
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise DeriveError(f"{where}: expected an expression string, got {text!r}")
    text = str(text)
    if not text.strip():
        raise DeriveError(f"{where}: empty expression")
    if len(text) > MAX_EXPR_LEN:
        raise DeriveError(f"{where}: expression longer than {MAX_EXPR_LEN} characters")
    if not _ALLOWED_CHARS.match(text):
        bad = sorted({c for c in text if not _ALLOWED_CHARS.match(c)})
        raise DeriveError(f"{where}: character(s) {' '.join(repr(c) for c in bad)} not allowed "
                          "(use numbers, names, + - * / ^ ** and parentheses)")
    funcs = _functions()
    try:
        toks = list(tokenize.generate_tokens(io.StringIO(text).readline))
    except (tokenize.TokenError, IndentationError, SyntaxError) as e:
        raise DeriveError(f"{where}: cannot read {text!r}: {e}") from None
    for t in toks:
        if t.type == tokenize.NAME and t.string not in symbols and t.string not in funcs:
            known = ", ".join(sorted(symbols))
            raise DeriveError(f"{where}: unknown symbol {t.string!r} in {text!r} (declared: {known}; "
                              f"functions: {', '.join(FUNCTIONS)})")
    glob = {"Integer": sp.Integer, "Float": sp.Float, "Rational": sp.Rational, **funcs}
    try:
        expr = parse_expr(text, local_dict=dict(symbols), global_dict=glob,
                          transformations=standard_transformations + (convert_xor,), evaluate=True)
    except Exception as e:  # SyntaxError, TypeError from e.g. sin(1, 2), ...
        raise DeriveError(f"{where}: cannot parse {text!r}: {type(e).__name__}: {e}") from None
    if not isinstance(expr, sp.Expr):
        raise DeriveError(f"{where}: {text!r} is not a scalar expression")
    extra = expr.free_symbols - set(symbols.values())
    if extra:
        raise DeriveError(f"{where}: unknown symbol(s) {', '.join(sorted(map(str, extra)))}")
    if expr.has(sp.I) or expr.has(sp.zoo) or expr.has(sp.nan) or expr.has(sp.oo):
        raise DeriveError(f"{where}: {text!r} is not a finite real expression")
    return expr


# ---- the model description -------------------------------------------------------------
@dataclass(frozen=True)
class LagrangianSpec:
    """T, V and generalised forces of a model, as text, plus parameter values."""
    name: str
    coordinates: tuple            # generalised coordinates; velocities are <name>dot
    T: str
    V: str
    forces: tuple                 # ((coordinate, expression), ...); missing coordinates: 0
    parameters: tuple             # ((name, value), ...)
    input: str = "u"
    description: str = ""
    source: str = ""
    u_max: float = 30.0
    box: tuple = ()               # ((state name, half-width), ...) for the analysis
    linearise_at: tuple = ()      # ((state name, value), ...) operating point (default: origin)
    keep_symbolic: tuple = ()     # parameter names never substituted by drop_zero (gain symbols)

    @property
    def state_names(self) -> list[str]:
        out = []
        for q in self.coordinates:
            out += [q, q + "dot"]
        return out

    @property
    def params(self) -> dict:
        return dict(self.parameters)


def _check_name(name, where):
    if not isinstance(name, str) or not _NAME_RE.match(name) or name in FUNCTIONS:
        raise DeriveError(f"{where}: {name!r} is not a usable symbol name (letters, digits, _; "
                          "not a function name)")
    return name


def _num(where, v) -> float:
    return finite_number(v, where, DeriveError)


def spec_from_dict(data: dict, source: str = "") -> LagrangianSpec:
    """A ``kind = "lagrangian"`` model file -> LagrangianSpec (validated, expressions parsed)."""
    where = source or "model"
    meta = data.get("model")
    if not isinstance(meta, dict):
        raise DeriveError(f"{where}: missing [model] table")
    if meta.get("kind") != "lagrangian":
        raise DeriveError(f"{where}: [model] kind must be 'lagrangian' here, got {meta.get('kind')!r}")
    lag = data.get("lagrangian")
    if not isinstance(lag, dict):
        raise DeriveError(f"{where}: missing [lagrangian] table (coordinates, T, V, forces)")
    known_keys = {"coordinates", "T", "V", "forces", "input"}
    for k in lag:
        if k not in known_keys:
            raise DeriveError(f"{where}: unknown key lagrangian.{k} (known: {', '.join(sorted(known_keys))})")
    coords = lag.get("coordinates")
    if not isinstance(coords, list) or not coords:
        raise DeriveError(f"{where}: lagrangian.coordinates must be a non-empty list of names")
    coords = tuple(_check_name(c, f"{where}: lagrangian.coordinates") for c in coords)
    if len(coords) > 4:
        raise DeriveError(f"{where}: at most 4 coordinates (8 states) are supported")
    inp = _check_name(lag.get("input", "u"), f"{where}: lagrangian.input")
    for k in ("T", "V"):
        if k not in lag:
            raise DeriveError(f"{where}: lagrangian.{k} is required")
    forces = lag.get("forces", {})
    if not isinstance(forces, dict):
        raise DeriveError(f"{where}: [lagrangian.forces] must be a table coordinate = \"expression\"")
    for c in forces:
        if c not in coords:
            raise DeriveError(f"{where}: lagrangian.forces.{c}: {c!r} is not a coordinate "
                              f"({', '.join(coords)})")
    raw = data.get("parameters", {})
    if not isinstance(raw, dict):
        raise DeriveError(f"{where}: [parameters] must be a table name = number")
    params = tuple((_check_name(k, f"{where}: parameters"), _num(f"{where}: parameters.{k}", v))
                   for k, v in raw.items())
    limits = data.get("limits", {})
    for k in limits:
        if k != "u_max":
            raise DeriveError(f"{where}: unknown key limits.{k} (a Lagrangian model knows u_max; "
                              "the analysis box goes in [analysis] box)")
    u_max = _num(f"{where}: limits.u_max", limits.get("u_max", 30.0))
    if u_max <= 0:
        raise DeriveError(f"{where}: limits.u_max must be positive")
    spec = LagrangianSpec(name=str(meta.get("name") or Path(source).stem or "user"),
                          coordinates=coords, T=str(lag["T"]), V=str(lag["V"]),
                          forces=tuple((c, str(forces[c])) for c in coords if c in forces),
                          parameters=params, input=inp, description=str(meta.get("description", "")),
                          source=source, u_max=u_max)
    states = spec.state_names
    ana = data.get("analysis", {})
    for k in ana:
        if k not in ("box", "operating_point"):
            raise DeriveError(f"{where}: unknown key analysis.{k} (known: box, operating_point)")
    box, op = ana.get("box", {}), ana.get("operating_point", {})
    for tbl, nm in ((box, "box"), (op, "operating_point")):
        if not isinstance(tbl, dict):
            raise DeriveError(f"{where}: analysis.{nm} must be a table state = number")
        for k in tbl:
            if k not in states:
                raise DeriveError(f"{where}: analysis.{nm}.{k}: not a state ({', '.join(states)})")
    boxv = tuple((k, _num(f"{where}: analysis.box.{k}", box[k])) for k in states if k in box)
    if any(v <= 0 for _, v in boxv):
        raise DeriveError(f"{where}: analysis.box half-widths must be positive")
    opv = tuple((k, _num(f"{where}: analysis.operating_point.{k}", op[k])) for k in states if k in op)
    spec = LagrangianSpec(**{**spec.__dict__, "box": boxv, "linearise_at": opv})
    _symbols(spec)           # names distinct
    _parsed(spec)            # expressions valid (cached)
    return spec


def cart_pendulum_spec(params: dict, name="cart_pendulum", description="", source="",
                       limits: dict | None = None) -> LagrangianSpec:
    """The project's cart-pendulum (host/model/plant.py) as a Lagrangian.

    theta = 0 upright, positive leaning towards +x; the pendulum's centre of
    mass is at (x + l sin theta, l cos theta); I is its inertia about the
    centre of mass; b, c viscous friction of cart and pivot; coulomb the cart's
    Coulomb friction; u pushes the cart towards +x.
    """
    T = "(M + m)*xdot**2/2 + m*l*cos(theta)*xdot*thetadot + (I + m*l**2)*thetadot**2/2"
    V = "m*g*l*cos(theta)"
    forces = (("x", "u - b*xdot - coulomb*sign(xdot)"), ("theta", "-c*thetadot"))
    full = {"M": 0.0, "m": 0.0, "l": 0.0, "I": 0.0, "b": 0.0, "g": 0.0, "c": 0.0, "coulomb": 0.0}
    full.update({k: float(v) for k, v in params.items() if k in full})
    lim = limits or {}
    box = (("x", lim.get("x_max", DEFAULT_LIMITS["x_max"])), ("xdot", 1.0),
           ("theta", lim.get("theta_max", DEFAULT_LIMITS["theta_max"])),
           ("thetadot", 1.0))
    return LagrangianSpec(name=name, coordinates=("x", "theta"), T=T, V=V, forces=forces,
                          parameters=tuple(full.items()), description=description, source=source,
                          u_max=float(lim.get("u_max", 30.0)), box=box)






# ---- symbols and parsing (cached per structure) ----------------------------------------
def _structure(spec: LagrangianSpec, zero: frozenset):
    return (spec.coordinates, spec.T, spec.V, spec.forces, tuple(k for k, _ in spec.parameters),
            spec.input, zero)


def _symbols(spec: LagrangianSpec) -> dict:
    sp = _sp()
    names = {}

    def add(n, role):
        if n in names:
            raise DeriveError(f"{spec.source or spec.name}: symbol {n!r} is declared twice "
                              f"({names[n][1]} and {role})")
        names[n] = (sp.Symbol(n, real=True), role)

    for q in spec.coordinates:
        add(q, "coordinate")
        add(q + "dot", "velocity")
        add(q + "ddot", "acceleration")
    add(spec.input, "input")
    for k, _ in spec.parameters:
        add(k, "parameter")
    return {k: v[0] for k, v in names.items()}


@functools.lru_cache(maxsize=64)
def _parsed_cached(structure):
    coords, T, V, forces, pnames, inp, _zero = structure
    spec = LagrangianSpec(name="", coordinates=coords, T=T, V=V, forces=forces,
                          parameters=tuple((k, 0.0) for k in pnames), input=inp)
    syms = _symbols(spec)
    energy_syms = {k: v for k, v in syms.items() if not k.endswith("ddot") and k != inp}
    force_syms = {k: v for k, v in syms.items() if not k.endswith("ddot")}
    Te = parse_expression(T, energy_syms, "lagrangian.T")
    Ve = parse_expression(V, energy_syms, "lagrangian.V")
    fd = dict(forces)
    Qe = tuple(parse_expression(fd[q], force_syms, f"lagrangian.forces.{q}") if q in fd else _sp().Integer(0)
               for q in coords)
    for q in coords:
        if Ve.has(syms[q + "dot"]):
            raise DeriveError(f"lagrangian.V depends on the velocity {q}dot: a potential depends on "
                              "the coordinates only")
    return Te, Ve, Qe


def _parsed(spec: LagrangianSpec):
    return _parsed_cached(_structure(spec, frozenset()))


# ---- the derivation -------------------------------------------------------------------------
@dataclass
class Derivation:
    spec: LagrangianSpec
    symbols: dict
    q: list
    qd: list
    qdd: list
    u: object
    param_symbols: list
    T: object
    V: object
    L: object
    Q: list
    ddt_dL_dqd: object          # Matrix, seed 000 eq. 5
    minus_dL_dq: object         # Matrix, eq. 6
    finer: object               # Matrix, inertial forces (eq. 10): Lagrange's equations are finer = 0
    mass: object                # eq. 9
    stiffness: object           # eq. 7
    damping: object             # eq. 8
    accelerations: object       # Matrix qddot(q, qdot, u)
    state: list
    f: object                   # Matrix f(x, u), eq. 13
    A: object                   # Matrix df/dx, eq. 14
    B: object                   # Matrix df/du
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
            sp = _sp()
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

    def equilibria(self, u0=0.0) -> list[dict]:
        return find_equilibria(self, u0)


def simplify(e):
    """Display simplification: cheap first, full simplify only for small expressions."""
    sp = _sp()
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
    sp = _sp()
    signs = {a: sp.Dummy(f"sgn{i}", real=True) for i, a in enumerate(e.atoms(sp.sign))}
    e = sp.cancel(sp.together(e.xreplace(signs)))
    return e.xreplace({v: k for k, v in signs.items()})


def _ddt(expr, q, qd, qdd):
    """Total time derivative along (q, qdot, qddot)."""
    sp = _sp()
    return sp.expand(sum(sp.diff(expr, a) * b for a, b in zip(q + qd, qd + qdd)))


def _kill_delta(e):
    sp = _sp()
    return e.replace(lambda a: isinstance(a, sp.DiracDelta), lambda a: sp.Integer(0))


@functools.lru_cache(maxsize=64)
def _derive_cached(structure):
    sp = _sp()
    coords, _T, _V, _forces, pnames, inp, zero = structure
    spec_shell = LagrangianSpec(name="", coordinates=coords, T=_T, V=_V, forces=_forces,
                                parameters=tuple((k, 0.0) for k in pnames), input=inp)
    syms = _symbols(spec_shell)
    T, V, Q = _parsed_cached(structure[:-1] + (frozenset(),))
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
        raise DeriveError("the equations are not linear in the accelerations (T must be quadratic "
                          "in the velocities)")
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
    return dict(symbols=syms, q=q, qd=qd, qdd=qdd, u=u, param_symbols=psyms, T=T, V=V, L=L, Q=Q,
                ddt_dL_dqd=ddt, minus_dL_dq=mdq, finer=finer, mass=mass, stiffness=stiff,
                damping=damp, accelerations=acc, state=state, f=f, A=A, B=B)


_DERIVATIONS: dict = {}


def derive(spec: LagrangianSpec, drop_zero: bool = False) -> Derivation:
    """Derive everything for ``spec``.

    drop_zero: substitute parameters whose value is 0 before deriving (the
    symbolic output then reads like the paper's; e.g. seed 000 has I = b = 0).
    The numeric functions take all parameter values either way.
    """
    zero = frozenset(k for k, v in spec.parameters if v == 0.0 and k not in spec.keep_symbolic) \
        if drop_zero else frozenset()
    key = (_structure(spec, zero), spec)
    if key not in _DERIVATIONS:
        d = _derive_cached(_structure(spec, zero))
        _DERIVATIONS[key] = Derivation(spec=spec, zero_params=zero, **d)
    return _DERIVATIONS[key]


def with_symbolic_feedback(spec: LagrangianSpec) -> LagrangianSpec:
    """Replace the input by u = -(K_<state> * state + ...) with gain symbols (seed 000's Fnc).

    The gains become parameters so they show in the stiffness and damping
    matrices as in seed 000 eqs. 7-8.  Their stored value (0) is a
    placeholder, not a design: numbers evaluated with it are the open loop's;
    use :func:`gain_symbols` and :func:`closed_loop_equilibria`, which keep
    the gains symbolic.
    """
    names = [f"K_{s}" for s in spec.state_names]
    fb = "(-(" + " + ".join(f"{k}*{s}" for k, s in zip(names, spec.state_names)) + "))"
    pat = re.compile(rf"\b{re.escape(spec.input)}\b")
    forces = tuple((c, pat.sub(fb, e)) for c, e in spec.forces)
    return LagrangianSpec(**{**spec.__dict__, "forces": forces,
                             "parameters": spec.parameters + tuple((k, 0.0) for k in names),
                             "keep_symbolic": spec.keep_symbolic + tuple(names)})


def gain_symbols(spec: LagrangianSpec) -> list[str]:
    """The gain names :func:`with_symbolic_feedback` added (empty for an open-loop spec)."""
    return [k for k in spec.keep_symbolic if k in {f"K_{s}" for s in spec.state_names}]


def closed_loop_equilibria(d: Derivation) -> dict:
    """Equilibria of u = -K x with the gains kept symbolic (a spec from :func:`with_symbolic_feedback`).

    Solves Lagrange's equations at rest (qdot = qddot = 0) with the other
    parameters at their values.  Returns a dict with ``equations`` (the
    conditions, sympy expressions = 0), ``solutions`` (list of {coordinate:
    expression}; angles in [0, pi], repeating every 2 pi), ``conditions``
    (denominators that must not vanish, e.g. K_x) and ``solved`` (False when
    sympy cannot solve them in closed form; then only the origin is listed, if
    it is a solution).
    """
    sp = _sp()
    gains = set(gain_symbols(d.spec))
    vals = {s: v for s, v in d.numeric_subs().items() if str(s) not in gains}
    sub = {a: 0 for a in d.qd + d.qdd}
    eqs = [sp.nsimplify(sp.simplify(e.subs(sub).subs(vals)), rational=False) for e in d.finer]
    eqs = [e for e in eqs if e != 0]
    unknown = [c for c in d.q if any(e.has(c) for e in eqs)]
    solved = True
    try:
        sols = sp.solve(eqs, unknown, dict=True) if eqs else [{}]
    except (NotImplementedError, ValueError, TypeError):
        solved, sols = False, []
    if not solved:
        zero = {c: 0 for c in d.q}
        sols = [zero] if all(sp.simplify(e.subs(zero)) == 0 for e in eqs) else []
    out, conds = [], set()
    for s in sols:
        pt = {str(c): sp.simplify(s.get(c, 0)) for c in d.q}
        if any(v.has(sp.I) for v in pt.values()):
            continue
        for v in pt.values():
            den = sp.denom(sp.together(v))
            if den.free_symbols & {d.symbols[g] for g in gains}:
                conds.add(den)
        out.append(pt)
    free = [str(c) for c in d.q if c not in unknown]
    return {"equations": eqs, "solutions": out, "solved": solved, "free": free,
            "conditions": sorted(conds, key=str)}


# ---- equilibria ------------------------------------------------------------------------------
def _trig_coordinates(d: Derivation) -> set:
    sp = _sp()
    out = set()
    for e in list(d.f):
        for fn in e.atoms(sp.sin, sp.cos, sp.tan):
            out |= fn.free_symbols & set(d.q)
    return out


def find_equilibria(d: Derivation, u0=0.0) -> list[dict]:
    """Points with qdot = 0 and qddot = 0 for the constant input u0.

    Solved by sympy with the parameter values substituted; coordinates that do
    not appear are free (a line of equilibria; reported as 0).  Angles in
    trigonometric functions are reported in (-pi, pi]; the equilibria repeat
    every 2 pi.  Falls back to a numeric root search if sympy cannot solve.
    """
    sp = _sp()
    vals = d.numeric_subs()
    sub = {a: 0 for a in d.qd + d.qdd}
    sub[d.u] = u0
    eqs = [sp.nsimplify(sp.simplify(e.subs(sub).subs(vals)), rational=False) for e in d.finer]
    eqs = [e for e in eqs if e != 0]
    unknown = [c for c in d.q if any(e.has(c) for e in eqs)]
    free = [str(c) for c in d.q if c not in unknown]
    sols = []
    if not eqs:
        sols = [{}]
    else:
        try:
            res = sp.solve(eqs, unknown, dict=True)
            for r in res:
                pt = {}
                ok = True
                for c in unknown:
                    v = r.get(c, None)
                    if v is None or v.free_symbols:
                        v = 0  # a one-parameter family: representative
                    v = complex(sp.N(v))
                    if abs(v.imag) > 1e-9:
                        ok = False
                        break
                    pt[str(c)] = v.real
                if ok:
                    sols.append(pt)
        except (NotImplementedError, ValueError, TypeError):
            sols = []
        if not sols:
            sols = _numeric_equilibria(d, eqs, unknown)
    trig = {str(c) for c in _trig_coordinates(d)}
    out, seen = [], set()
    for pt in sols:
        for k in list(pt):
            if k in trig:
                v = math.remainder(pt[k], 2 * math.pi)
                pt[k] = math.pi if abs(v + math.pi) < 1e-9 else v
        key = tuple(round(pt.get(str(c), 0.0), 7) for c in d.q)
        if key in seen:
            continue
        seen.add(key)
        state = {}
        for c in d.q:
            state[str(c)] = float(pt.get(str(c), 0.0))
            state[str(c) + "dot"] = 0.0
        out.append({"state": state, "free": free})
    out.sort(key=lambda e: [abs(e["state"][str(c)]) for c in d.q])
    return out


def _numeric_equilibria(d, eqs, unknown):
    from scipy.optimize import fsolve
    sp = _sp()
    fn = sp.lambdify(unknown, eqs, modules="numpy")
    grid = np.linspace(-math.pi, math.pi, 9)
    found = []
    for start in np.array(np.meshgrid(*[grid] * len(unknown))).reshape(len(unknown), -1).T:
        sol, info, ier, _ = fsolve(lambda v: np.array(fn(*v), float), start, full_output=True)
        if ier == 1 and np.max(np.abs(fn(*sol))) < 1e-9:
            found.append({str(c): float(v) for c, v in zip(unknown, sol)})
    return found


def classify(eigenvalues, tol=1e-9) -> dict:
    """Lyapunov's indirect method on a set of eigenvalues."""
    ev = [complex(e) for e in eigenvalues]
    scale = max([1.0] + [abs(e) for e in ev])
    rhp = [e for e in ev if e.real > tol * scale]
    axis = [e for e in ev if abs(e.real) <= tol * scale]
    if rhp:
        verdict = "unstable"
    elif not axis:
        verdict = "asymptotically stable"
    else:
        verdict = "marginal"
    return {"verdict": verdict, "eigenvalues": ev, "n_right_half_plane": len(rhp),
            "n_imaginary_axis": len(axis),
            "max_real_part": max(e.real for e in ev) if ev else float("nan")}


def classify_equilibrium(d: Derivation, eq: dict, u0=0.0) -> dict:
    """Eigenvalues of the linearisation at ``eq`` and the potential's Hessian there."""
    sp = _sp()
    x0 = [eq["state"][str(s)] for s in d.state]
    A, B = d.linearise(x0, u0)
    out = classify(np.linalg.eigvals(A))
    # Lagrange-Dirichlet: a strict minimum of V (in the coordinates V depends on) -> stable in them
    vals = d.numeric_subs()
    inV = [c for c in d.q if d.V.has(c)]
    if inV:
        H = sp.hessian(d.V, inV).subs(vals).subs({c: eq["state"][str(c)] for c in d.q})
        Hn = np.array(H.evalf(), dtype=float)
        ev = np.linalg.eigvalsh(Hn)
        out["potential_minimum"] = bool(np.all(ev > 1e-12))
        out["potential_hessian_eigenvalues"] = [float(v) for v in ev]
    else:
        out["potential_minimum"] = False
    out["cyclic_coordinates"] = [str(c) for c in d.q if not d.V.has(c)]
    cyclic = [c for c in d.q if not d.L.has(c)]          # L independent of c: its momentum is conserved
    others = [c for c in d.q if c not in inV and c not in cyclic]
    if out["verdict"] == "marginal" and out["potential_minimum"] and not others:
        vel = ", ".join([str(c) for c in inV] + [str(v) for v in d.qd])
        if cyclic:
            cyc = ", ".join(str(c) for c in cyclic)
            out["note"] = (f"no eigenvalue in the right half-plane; V has a strict minimum in "
                           f"{', '.join(str(c) for c in inV)} and {cyc} is cyclic: after Routh reduction of "
                           f"{cyc}, Lagrange-Dirichlet gives stability in ({vel}) (E = T + V is positive "
                           "definite in them and does not grow while the forces do no positive work, u = 0); "
                           f"not in {cyc}, which drifts with its momentum. The linearisation alone is "
                           "inconclusive")
        else:
            out["note"] = ("no eigenvalue in the right half-plane and V has a strict minimum: stable "
                           "(Lagrange-Dirichlet, while the forces do no positive work, u = 0); the "
                           "linearisation alone is inconclusive")
    elif out["verdict"] == "marginal" and out["potential_minimum"]:
        out["note"] = (f"V has a strict minimum in {', '.join(str(c) for c in inV)} only and "
                       f"{', '.join(str(c) for c in others)} is not cyclic: Lagrange-Dirichlet does not "
                       "apply; the linearisation alone is inconclusive")
    elif out["verdict"] == "marginal":
        out["note"] = "eigenvalues on the imaginary axis: the linearisation is inconclusive"
    return out


# ---- the project's models ---------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _cart_pendulum_derivation() -> Derivation:
    return derive(cart_pendulum_spec({}))


def cart_pendulum_derivation() -> Derivation:
    """The generic cart-pendulum derivation (all parameters symbolic), cached."""
    return _cart_pendulum_derivation()


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pendulum"


@functools.lru_cache(maxsize=None)
def _cart_pendulum_jacobian_functions():
    """The generic cart-pendulum's A(x, u, p) and B(x, u, p) as NumPy functions.

    They are sympy's lambdified code of the derivation above.  Deriving takes about a second (and importing
    sympy another half), which every ``pendulum gains`` would pay, so the generated source is kept in a
    cache file (``~/.cache/pendulum``, or ``$XDG_CACHE_HOME/pendulum``) keyed by a hash of this module's
    source, the Lagrangian's structure and sympy's version; any change to either derives anew.  Without
    a writable cache the derivation simply runs every time.
    """
    import hashlib
    import inspect
    import json
    from importlib.metadata import version
    spec = cart_pendulum_spec({})
    key = hashlib.sha256(repr((_structure(spec, frozenset()), version("sympy"),
                               Path(__file__).read_bytes())).encode()).hexdigest()[:24]
    path = _cache_dir() / f"cart_pendulum_AB_{key}.json"
    try:
        cached = json.loads(path.read_text())
    except (OSError, ValueError):
        d = cart_pendulum_derivation()
        cached = {"params": [str(s) for s in d.param_symbols]}
        for name in ("A", "B"):
            fn, shape = d._fn(name)
            cached[name] = {"source": inspect.getsource(fn), "shape": list(shape)}
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(cached))
            os.replace(tmp, path)
        except OSError:
            pass
    out = []
    for name in ("A", "B"):
        namespace = dict(vars(np))
        exec(compile(cached[name]["source"], f"<cart_pendulum {name}>", "exec"), namespace)
        out.append((namespace["_lambdifygenerated"], tuple(cached[name]["shape"])))
    return cached["params"], out[0], out[1]


def cart_pendulum_linearisation(params: dict, x0=None, u0=0.0):
    """(A, B) of the cart_pendulum model at (x0, u0), from the symbolic A(x), B(x) of its Lagrangian.

    Coulomb friction is left out, as the numeric Jacobian of host.model.plant does
    (Derivation.A itself keeps the Coulomb force and takes d sign/d xdot = 0).
    """
    names, (fA, shA), (fB, shB) = _cart_pendulum_jacobian_functions()
    vals = {"M": 0.0, "m": 0.0, "l": 0.0, "I": 0.0, "b": 0.0, "g": 0.0, "c": 0.0}
    vals.update({k: float(v) for k, v in params.items() if k in vals})
    vals["coulomb"] = 0.0   # left out entirely (not differentiable at rest)
    p = [vals[n] for n in names]
    x0 = [0.0] * 4 if x0 is None else [float(v) for v in np.asarray(x0, float)]
    A = np.array(fA(x0, float(u0), p), dtype=float).reshape(shA)
    B = np.array(fB(x0, float(u0), p), dtype=float).reshape(shB)
    return A, B.reshape(4, 1)

"""Lagrangian model files: the restricted expression parser, the schema of a ``kind = "lagrangian"`` file
(:class:`LagrangianSpec`, :func:`spec_from_dict`) and the cart-pendulum written as one
(:func:`cart_pendulum_spec`).

User expressions are parsed by sympy's ``parse_expr`` in a closed namespace:
the text is tokenised first and every name must be a declared symbol or one of
:data:`FUNCTIONS`; nothing else reaches Python's eval.  A spec's expressions are parsed once per structure
(:func:`structure`: the text with the parameters' names, not their values).
"""

from __future__ import annotations

import functools
import io
import re
import tokenize
from dataclasses import dataclass
from pathlib import Path

from host.model.limits import DEFAULT_LIMITS
from host.model.numbers import finite_number
from host.errors import DeriveError

MAX_EXPR_LEN = 4000


def lazy_sympy():
    """sympy, imported on first use (it takes about half a second)."""
    import sympy

    return sympy


# ---- restricted parsing ------------------------------------------------------------
def _functions():
    sp = lazy_sympy()
    return {
        "sin": sp.sin,
        "cos": sp.cos,
        "tan": sp.tan,
        "asin": sp.asin,
        "acos": sp.acos,
        "atan": sp.atan,
        "atan2": sp.atan2,
        "sinh": sp.sinh,
        "cosh": sp.cosh,
        "tanh": sp.tanh,
        "exp": sp.exp,
        "log": sp.log,
        "sqrt": sp.sqrt,
        "Abs": sp.Abs,
        "abs": sp.Abs,
        "sign": sp.sign,
        "pi": sp.pi,
    }


FUNCTIONS = (
    "sin",
    "cos",
    "tan",
    "asin",
    "acos",
    "atan",
    "atan2",
    "sinh",
    "cosh",
    "tanh",
    "exp",
    "log",
    "sqrt",
    "Abs",
    "abs",
    "sign",
    "pi",
)
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_ALLOWED_CHARS = re.compile(r"^[A-Za-z0-9_ \t+\-*/^().,]*$")


def parse_expression(text, symbols: dict, where: str):
    """Parse ``text`` with only ``symbols`` (name -> Symbol) and :data:`FUNCTIONS`.

    Raises DeriveError naming ``where`` for anything else: unknown names,
    attribute access, keywords, strings, syntax errors.
    """
    sp = lazy_sympy()
    from sympy.parsing.sympy_parser import (
        convert_xor,
        implicit_multiplication_application,
        parse_expr,
        standard_transformations,
    )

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
        raise DeriveError(
            f"{where}: character(s) {' '.join(repr(c) for c in bad)} not allowed "
            "(use numbers, names, + - * / ^ ** and parentheses)"
        )
    funcs = _functions()
    try:
        toks = list(tokenize.generate_tokens(io.StringIO(text).readline))
    except (tokenize.TokenError, IndentationError, SyntaxError) as e:
        raise DeriveError(f"{where}: cannot read {text!r}: {e}") from None
    for t in toks:
        if t.type == tokenize.NAME and t.string not in symbols and t.string not in funcs:
            known = ", ".join(sorted(symbols))
            raise DeriveError(
                f"{where}: unknown symbol {t.string!r} in {text!r} (declared: {known}; "
                f"functions: {', '.join(FUNCTIONS)})"
            )
    glob = {"Integer": sp.Integer, "Float": sp.Float, "Rational": sp.Rational, **funcs}
    try:
        expr = parse_expr(
            text,
            local_dict=dict(symbols),
            global_dict=glob,
            transformations=standard_transformations + (convert_xor,),
            evaluate=True,
        )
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
    coordinates: tuple  # generalised coordinates; velocities are <name>dot
    T: str
    V: str
    forces: tuple  # ((coordinate, expression), ...); missing coordinates: 0
    parameters: tuple  # ((name, value), ...)
    input: str = "u"
    description: str = ""
    source: str = ""
    u_max: float = 30.0
    box: tuple = ()  # ((state name, half-width), ...) for the analysis
    linearise_at: tuple = ()  # ((state name, value), ...) operating point (default: origin)
    keep_symbolic: tuple = ()  # parameter names never substituted by drop_zero (gain symbols)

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
        raise DeriveError(f"{where}: {name!r} is not a usable symbol name (letters, digits, _; not a function name)")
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
        raise DeriveError(f'{where}: [lagrangian.forces] must be a table coordinate = "expression"')
    for c in forces:
        if c not in coords:
            raise DeriveError(f"{where}: lagrangian.forces.{c}: {c!r} is not a coordinate ({', '.join(coords)})")
    raw = data.get("parameters", {})
    if not isinstance(raw, dict):
        raise DeriveError(f"{where}: [parameters] must be a table name = number")
    params = tuple(
        (_check_name(k, f"{where}: parameters"), _num(f"{where}: parameters.{k}", v)) for k, v in raw.items()
    )
    limits = data.get("limits", {})
    for k in limits:
        if k != "u_max":
            raise DeriveError(
                f"{where}: unknown key limits.{k} (a Lagrangian model knows u_max; "
                "the analysis box goes in [analysis] box)"
            )
    u_max = _num(f"{where}: limits.u_max", limits.get("u_max", 30.0))
    if u_max <= 0:
        raise DeriveError(f"{where}: limits.u_max must be positive")
    spec = LagrangianSpec(
        name=str(meta.get("name") or Path(source).stem or "user"),
        coordinates=coords,
        T=str(lag["T"]),
        V=str(lag["V"]),
        forces=tuple((c, str(forces[c])) for c in coords if c in forces),
        parameters=params,
        input=inp,
        description=str(meta.get("description", "")),
        source=source,
        u_max=u_max,
    )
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
    spec_symbols(spec)  # names distinct
    _parsed(spec)  # expressions valid (cached)
    return spec


def cart_pendulum_spec(
    params: dict, name="cart_pendulum", description="", source="", limits: dict | None = None
) -> LagrangianSpec:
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
    box = (
        ("x", lim.get("x_max", DEFAULT_LIMITS["x_max"])),
        ("xdot", 1.0),
        ("theta", lim.get("theta_max", DEFAULT_LIMITS["theta_max"])),
        ("thetadot", 1.0),
    )
    return LagrangianSpec(
        name=name,
        coordinates=("x", "theta"),
        T=T,
        V=V,
        forces=forces,
        parameters=tuple(full.items()),
        description=description,
        source=source,
        u_max=float(lim.get("u_max", 30.0)),
        box=box,
    )


# ---- symbols and parsing (cached per structure) ----------------------------------------
def structure(spec: LagrangianSpec, zero: frozenset = frozenset()) -> tuple:
    """The spec's structure: its text and parameter names without their values, and the parameters ``zero``
    substituted by 0 (the key of the parse and derivation caches)."""
    return (spec.coordinates, spec.T, spec.V, spec.forces, tuple(k for k, _ in spec.parameters), spec.input, zero)


def spec_symbols(spec: LagrangianSpec) -> dict:
    """name -> real sympy Symbol for the coordinates, their velocities and accelerations, the input and the
    parameters; DeriveError for a name declared twice."""
    sp = lazy_sympy()
    names: dict[str, tuple] = {}

    def add(n, role):
        if n in names:
            raise DeriveError(f"{spec.source or spec.name}: symbol {n!r} is declared twice ({names[n][1]} and {role})")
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
def parse_structure(key: tuple):
    """(T, V, (Q_1, ...)) of a :func:`structure` as sympy expressions, parsed once (cached)."""
    coords, T, V, forces, pnames, inp, _zero = key
    spec = LagrangianSpec(
        name="", coordinates=coords, T=T, V=V, forces=forces, parameters=tuple((k, 0.0) for k in pnames), input=inp
    )
    syms = spec_symbols(spec)
    energy_syms = {k: v for k, v in syms.items() if not k.endswith("ddot") and k != inp}
    force_syms = {k: v for k, v in syms.items() if not k.endswith("ddot")}
    Te = parse_expression(T, energy_syms, "lagrangian.T")
    Ve = parse_expression(V, energy_syms, "lagrangian.V")
    fd = dict(forces)
    Qe = tuple(
        parse_expression(fd[q], force_syms, f"lagrangian.forces.{q}") if q in fd else lazy_sympy().Integer(0)
        for q in coords
    )
    for q in coords:
        if Ve.has(syms[q + "dot"]):
            raise DeriveError(
                f"lagrangian.V depends on the velocity {q}dot: a potential depends on the coordinates only"
            )
    return Te, Ve, Qe


def _parsed(spec: LagrangianSpec):
    return parse_structure(structure(spec, frozenset()))

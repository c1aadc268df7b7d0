"""The disk cache of the cart-pendulum's linearisation: its A(x, u, p), B(x, u, p) as NumPy functions, the
derivation's lambdified source kept in ``~/.cache/pendulum`` so that a command that only designs need not
import sympy and derive."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from host.cache import cache_dir, write_atomically

from host.model import derivation, model_file
from host.model.derivation import cart_pendulum_derivation
from host.model.model_file import cart_pendulum_spec, structure


@functools.lru_cache(maxsize=None)
def _cart_pendulum_jacobian_functions():
    """The generic cart-pendulum's A(x, u, p) and B(x, u, p) as NumPy functions.

    They are sympy's lambdified code of :func:`host.model.derivation.cart_pendulum_derivation`.  Deriving takes
    about a second (and importing sympy another half), which every ``pendulum gains`` would pay, so the
    generated source is kept in a cache file (``~/.cache/pendulum``, or ``$XDG_CACHE_HOME/pendulum``) keyed by a
    hash of the sources of the parser, the derivation and this module, the Lagrangian's structure and sympy's
    version; any change to either derives anew.  Without a writable cache the derivation simply runs every
    time.
    """
    import hashlib
    import inspect
    import json
    from importlib.metadata import version

    spec = cart_pendulum_spec({})
    sources = tuple(Path(f).read_bytes() for f in (model_file.__file__, derivation.__file__, __file__))
    key = hashlib.sha256(repr((structure(spec, frozenset()), version("sympy"), sources)).encode()).hexdigest()[:24]
    path = cache_dir() / f"cart_pendulum_AB_{key}.json"
    try:
        cached = json.loads(path.read_text())
    except (OSError, ValueError):
        d = cart_pendulum_derivation()
        cached = {"params": [str(s) for s in d.param_symbols]}
        for name in ("A", "B"):
            fn, shape = d._fn(name)
            cached[name] = {"source": inspect.getsource(fn), "shape": list(shape)}
        write_atomically(path, json.dumps(cached))  # not writable: derived again next time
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
    vals["coulomb"] = 0.0  # left out entirely (not differentiable at rest)
    p = [vals[n] for n in names]
    x0 = [0.0] * 4 if x0 is None else [float(v) for v in np.asarray(x0, float)]
    A = np.array(fA(x0, float(u0), p), dtype=float).reshape(shA)
    B = np.array(fB(x0, float(u0), p), dtype=float).reshape(shB)
    return A, B.reshape(4, 1)

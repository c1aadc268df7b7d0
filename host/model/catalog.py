"""Where models come from: the built-in model files (``host/model/data``) and user TOML files.

* :func:`load_model` -- a plant for gain design and simulation (``cart_pendulum`` or ``linear``);
* :func:`load_spec` -- a Lagrangian for ``pendulum derive`` / ``analyze`` (a ``lagrangian`` file, or a
  ``cart_pendulum`` model written as one).

Built-in names: ``seed000``, ``seed001`` (the paper's printed linear model), ``seed002`` (the rig; alias
``rig``), and the Lagrangians ``seed001_lagrangian`` and ``damped_pendulum``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from host.errors import DeriveError, ModelError
from host.model.model_file import LagrangianSpec, cart_pendulum_spec, spec_from_dict
from host.model.plant import Model, model_from_dict

MODELS_DIR = Path(__file__).resolve().parent / "data"
LAGRANGIAN_DIR = MODELS_DIR / "lagrangian"
ALIASES = {"rig": "seed002"}


def builtin_names() -> list[str]:
    """Names of the built-in plant models (for :func:`load_model`)."""
    return sorted(p.stem for p in MODELS_DIR.glob("*.toml"))


def builtin_lagrangian_names() -> list[str]:
    """Names of the built-in Lagrangian files (for :func:`load_spec`, besides every plant model)."""
    return sorted(p.stem for p in LAGRANGIAN_DIR.glob("*.toml"))


def _read_toml(path: Path, error: type[Exception]) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {e}") from None
    except OSError as e:
        raise error(f"{path}: cannot read: {e.strerror}") from None


def load_model(name_or_path: str) -> Model:
    """Load a built-in model by name or a user model file by path."""
    key = ALIASES.get(name_or_path, name_or_path)
    path = MODELS_DIR / f"{key}.toml"
    if not path.exists():
        path = Path(name_or_path)
        if not path.exists():
            raise ModelError(
                f"no model {name_or_path!r}: not a built-in ({', '.join(builtin_names())}, rig) and no such file; "
                "`pendulum models` lists the built-ins, or give a model file's path"
            )
    return model_from_dict(_read_toml(path, ModelError), str(path))


def load_spec(name_or_path: str) -> LagrangianSpec:
    """Built-in Lagrangian, built-in cart_pendulum model, or a user TOML file."""
    lag = LAGRANGIAN_DIR / f"{name_or_path}.toml"
    if lag.exists():
        return spec_from_dict(_read_toml(lag, DeriveError), str(lag))
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.exists():
        data = _read_toml(p, DeriveError)
        if isinstance(data.get("model"), dict) and data["model"].get("kind") == "lagrangian":
            return spec_from_dict(data, str(p))
    model = load_model(name_or_path)
    if model.kind == "cart_pendulum":
        return cart_pendulum_spec(model.params, model.name, model.description, model.source, model.limits)
    hint = (
        f"; its Lagrangian is the built-in {model.name}_lagrangian"
        if (LAGRANGIAN_DIR / f"{model.name}_lagrangian.toml").exists()
        else "; write one with kind = 'lagrangian' (see docs/modelling.md)"
    )
    raise DeriveError(
        f"model {model.name!r} is a numeric linear model (kind = 'linear'): it has no Lagrangian to derive from{hint}"
    )

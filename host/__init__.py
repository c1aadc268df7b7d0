"""Host bench for the Arduino Mega 2560 inverted-pendulum rig.

State order everywhere: (x, xdot, theta, thetadot), SI units, u = -K x,
theta = 0 upright and positive leaning towards +x, u positive pushes the cart
towards +x.  Papers that use another order are converted at the edge
(see host.model.plant).
"""

def _version() -> str:
    """The installed distribution's version (pyproject.toml is its one home)."""
    try:
        from importlib.metadata import version
        return version("pendulum-host")
    except Exception:       # run from a source tree without an install: read pyproject.toml itself
        import tomllib
        from pathlib import Path
        try:
            pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
            return tomllib.loads(pyproject.read_text())["project"]["version"]
        except (OSError, KeyError, ValueError):
            return "unknown"


__version__ = _version()

STATE_ORDER = ("x", "xdot", "theta", "thetadot")

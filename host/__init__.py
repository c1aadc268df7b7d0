"""Host bench for the Arduino Mega 2560 inverted-pendulum rig.

State order everywhere: (x, xdot, theta, thetadot), SI units, u = -K x,
theta = 0 upright and positive leaning towards +x, u positive pushes the cart
towards +x.  Papers that use another order are converted at the edge
(see host.model.plant).
"""


def _version() -> str:
    """The installed distribution's version, which the build took from firmware/src/core.h (its one home)."""
    try:
        from importlib.metadata import version

        return version("pendulum-host")
    except Exception:  # run from a source tree without an install: read core.h's CORE_FW_VERSION_* itself
        import re
        from pathlib import Path

        try:
            text = (Path(__file__).resolve().parent.parent / "firmware" / "src" / "core.h").read_text()
        except OSError:
            return "unknown"
        found = [
            re.search(rf"^#define\s+CORE_FW_VERSION_{part}\s+(\d+)\b", text, re.MULTILINE)
            for part in ("MAJOR", "MINOR", "PATCH")
        ]
        return ".".join(m[1] for m in found if m is not None) if all(found) else "unknown"


def __getattr__(name: str):
    # __version__ on first use: importlib.metadata costs every command's start ~50 ms, and most never print it
    if name == "__version__":
        globals()["__version__"] = v = _version()
        return v
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


STATE_ORDER = ("x", "xdot", "theta", "thetadot")

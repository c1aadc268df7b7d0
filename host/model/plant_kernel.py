"""The simulated board's plant step, compiled (csrc/plant_kernel.c through host.native).

:func:`steps_force` is ``substeps`` RK4 steps of the cart-pendulum under a force drive with the pendulum free,
each followed by the end stops: host/sim_plant.py's ``Plant._rk4_force`` and ``Plant._end_stops`` in the same
order, so bit for bit the same state (tests/test_sim_plant.py checks it), about five times faster per tick.
None where there is no C compiler: the plant then runs its Python reference.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

from host import native

SOURCE = Path(__file__).resolve().parent / "csrc" / "plant_kernel.c"
Params = ctypes.c_double * 8
State = ctypes.c_double * 4


@lru_cache(maxsize=None)
def _kernel():
    dbl, ptr = ctypes.c_double, ctypes.POINTER(ctypes.c_double)
    return native.function(
        SOURCE,
        "the simulated board's plant",
        "plant_steps_force",
        [ptr, ptr, dbl, ctypes.c_int, dbl, dbl, dbl, ptr],
        ctypes.c_int,
    )


def compiled() -> bool:
    """True when the plant runs the compiled step (the test environment must have it)."""
    return _kernel() is not None


class ForceStepper:
    """One plant's compiled step, its parameters packed once: M, m, l, I, g, c, b, coulomb."""

    def __init__(self, M, m, l, I, g, c, b, coulomb, x_max, theta_max, substeps):
        self._fn = _kernel()
        self._params = Params(M, m, l, I, g, c, b, coulomb)
        self._state = State()
        self._impacts = (ctypes.c_double * max(1, substeps))()
        self._x_max, self._theta_max, self._substeps = float(x_max), float(theta_max), int(substeps)

    @property
    def available(self) -> bool:
        return self._fn is not None

    def step(self, state: list[float], h: float, force: float) -> tuple[list[float], list[float]]:
        """The state after ``substeps`` steps of ``h`` with ``force`` held, and the end-stop impacts' |xdot|."""
        s = self._state
        s[0], s[1], s[2], s[3] = state
        n = self._fn(self._params, s, h, self._substeps, force, self._x_max, self._theta_max, self._impacts)
        return [s[0], s[1], s[2], s[3]], [self._impacts[i] for i in range(n)]

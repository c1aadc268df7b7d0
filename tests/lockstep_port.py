"""A pyserial-like port onto a :class:`host.sim_plant.SimBoard` in lockstep (the board advances only while
the host reads). It lives in host/simulation/person.py (``pendulum calibrate --simulate`` uses it too); this
module keeps the tests' import path.

    board = SimBoard(cfg)
    with Client(port=LockstepPort(board)) as c: ...
"""

from host.simulation.person import LockstepPort

__all__ = ["LockstepPort"]

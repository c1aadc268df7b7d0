"""A refused experiment leaves the log file of that name as it was (a reviewer lost a chirp log to a
`pendulum excite` that the board refused): the new log takes the name only once EXCITE is accepted.
The simulated board runs in lockstep (tests/lockstep_port.py): a refusal has nothing to do with time."""

import pytest

from host.errors import BoardRefused
from host.procedures import excite
from host.link.client import Client
from host.sim_plant import SimBoard
from lockstep_port import LockstepPort


def test_refused_excite_keeps_the_existing_file(tmp_path):
    log = tmp_path / "chirp.csv"
    log.write_text("an earlier measurement\n")
    with Client(port=LockstepPort(SimBoard()), timeout=2) as c:
        c.connect()
        c.clear_fault()  # first boot: PARAMS_INVALID; the cart is not referenced yet
        with pytest.raises(BoardRefused, match="referenced|zero|home"):
            excite.run(c, str(log), "chirp", amplitude=5.0, duration=1.0, f_start=1.0, f_end=2.0)
        with pytest.raises(BoardRefused):
            excite.run(c, str(log), "chirp", amplitude=500.0, duration=1.0, f_start=1.0, f_end=2.0)
    assert log.read_text() == "an earlier measurement\n"
    assert not list(tmp_path.glob("*.partial"))

"""Project-wide test settings: what counts as slow.

The fast set (``pytest -m "not slow"``) is meant to finish in under a minute; CI runs everything.  Every
processor-in-the-loop test (tests/pil/: simavr runs the real AVR image) and every end-to-end test with real
processes (test_e2e.py) is slow by definition, so they are marked here once instead of file by file; other
heavy tests carry ``@pytest.mark.slow`` themselves.
"""

from pathlib import Path

import pytest

from inproc_board import InProcBoard

_SLOW_PATHS = ("pil", "test_e2e.py")


def pytest_collection_modifyitems(config, items):
    here = Path(__file__).resolve().parent
    for item in items:
        rel = Path(str(item.fspath)).resolve().relative_to(here).parts
        if rel and rel[0] in _SLOW_PATHS:
            item.add_marker(pytest.mark.slow)
    # The slow tests first (a stable sort: file order otherwise): under pytest-xdist (make test, -n auto
    # --dist worksteal) the long ones then start early and the short ones fill the cores at the end.
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture
def board():
    """The bare firmware core ticking in process behind a pty (tests/inproc_board.py)."""
    with InProcBoard() as b:
        yield b


@pytest.fixture
def simboard():
    """The simulated board (the core and the nonlinear plant, with the hand) behind a pty."""
    from host.sim_plant import SimBoard

    with InProcBoard(sim=SimBoard()) as b:
        yield b


@pytest.fixture(autouse=True)
def _own_run_dir(tmp_path_factory, monkeypatch):
    """Each test its own run directory for `pendulum serve` records (host/link/server_port.py), so a server one
    test starts is never found by a command of another test running at the same time (pytest-xdist)."""
    monkeypatch.setenv("PENDULUM_RUN_DIR", str(tmp_path_factory.mktemp("run")))

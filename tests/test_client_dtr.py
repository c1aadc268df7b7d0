"""2f: opening a Mega's USB port toggles DTR as little as pyserial allows (host/link/client.py open_port).
pyserial is replaced by a recorder, so the order of the modem-line settings and the open is the evidence."""

from __future__ import annotations

import pytest

from host.link import client


class Recorder:
    def __init__(self, url, **kwargs):
        self.url, self.kwargs, self.events = url, kwargs, []

    def __setattr__(self, name, value):
        if name in ("dtr", "rts"):
            self.events.append((name, value))
        object.__setattr__(self, name, value)

    def open(self):
        self.events.append("open")


@pytest.fixture
def opened(monkeypatch):
    made = []

    def fake(url, **kwargs):
        assert kwargs.get("do_not_open"), "the port must be configured before it opens"
        made.append(Recorder(url, **kwargs))
        return made[-1]

    monkeypatch.setattr(client.serial, "serial_for_url", fake)
    return made


def test_posix_keeps_dtr_asserted_and_never_drops_it(opened, monkeypatch):
    monkeypatch.setattr(client.os, "name", "posix")
    client.open_port("/dev/ttyACM0")
    ev = opened[0].events
    assert ev == [("dtr", True), ("rts", True), "open"]
    assert opened[0].kwargs.get("exclusive") is True


def test_windows_opens_with_dtr_and_rts_off(opened, monkeypatch):
    monkeypatch.setattr(client.os, "name", "nt")
    monkeypatch.setattr(client, "_resets_on_open", lambda url: True)
    client.open_port("COM5")
    assert opened[0].events == [("dtr", False), ("rts", False), "open"]


def test_ptys_and_urls_are_left_alone(opened):
    client.open_port("/dev/pts/7")
    client.open_port("socket://127.0.0.1:5000")
    assert opened[0].events == ["open"] and opened[1].events == ["open"]
    assert "exclusive" not in opened[1].kwargs


def test_closing_clears_hupcl_so_the_next_open_does_not_reset(monkeypatch):
    import os
    import termios
    import tty

    master, slave = os.openpty()
    try:
        tty.setraw(slave)
        attrs = termios.tcgetattr(slave)
        attrs[2] |= termios.HUPCL
        termios.tcsetattr(slave, termios.TCSANOW, attrs)

        class Port:
            def fileno(self):
                return slave

        client._keep_dtr_on_close(Port())
        assert not termios.tcgetattr(slave)[2] & termios.HUPCL
    finally:
        os.close(master)
        os.close(slave)

"""A pyserial-like port onto a :class:`host.sim_plant.SimBoard` in lockstep: the board advances only while
the host reads, so a host session of many simulated seconds runs in a fraction of that (no threads, no pty).

    board = SimBoard(cfg)
    with Client(port=LockstepPort(board)) as c: ...

Each read with nothing to return ticks the board (at most ``ticks_per_read`` ticks, 10 ms each).
"""
from __future__ import annotations


class LockstepPort:
    name = "lockstep://sim"

    def __init__(self, board, ticks_per_read: int = 5):
        self.board = board
        self.ticks_per_read = ticks_per_read
        self.timeout = 0.05
        self._rx = bytearray()
        self.is_open = True

    def write(self, data: bytes) -> int:
        self.board.write(bytes(data))
        return len(data)

    def flush(self) -> None:
        pass

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    def read(self, n: int = 1) -> bytes:
        for _ in range(self.ticks_per_read):
            if self._rx:
                break
            self.board.tick()
            self._rx += self.board.read()
        out = bytes(self._rx[:n])
        del self._rx[:n]
        return out

    def reset_input_buffer(self) -> None:
        self._rx.clear()

    def close(self) -> None:
        self.is_open = False

"""A host on a simulated board's UART, in lockstep: send a command, tick the board until its reply.

The benchmarks and the reach sweep (:mod:`host.analysis.reach`) drive a :class:`host.sim_plant.SimBoard`
through this, over the wire protocol exactly as a host on a serial port would, but on the board's
simulated time (no threads, no pty): ``board.tick()`` advances 10 ms.
"""

from __future__ import annotations

from host.link import protocol as pr


class BoardError(RuntimeError):
    """The simulated board refused a command or did not answer."""


# parameters tied by a cross rule (docs/protocol.md "Rules") must travel in one frame: they go first
TIED_PARAMS = (
    "u_max",
    "u_full_scale",
    "capture_window",
    "capture_reach",
    "angle_limit",
    "cart_soft_limit",
    "soft_limit_margin",
    "rail_switch_x",
)


class LockstepLink:
    """Commands to ``board`` (anything with ``write``, ``read`` and ``tick``) and their replies."""

    def __init__(self, board):
        self.board = board
        self.dec = pr.StreamDecoder()
        self.seq = 0

    def command(self, msg: pr.Message, max_ticks: int = 20):
        self.seq = (self.seq + 1) & 0xFF
        self.board.write(pr.encode(msg, self.seq))
        for _ in range(max_ticks):
            self.board.tick()
            for fr in self.dec.feed(self.board.read()):
                if fr.seq == self.seq and fr.type >= 0x80 and fr.type != pr.MSG["TELEMETRY"]:
                    return pr.parse(fr)
        raise BoardError(f"no reply to {msg.name}")

    def ok(self, msg: pr.Message):
        r = self.command(msg)
        if isinstance(r, pr.Nack):
            raise BoardError(r.describe())
        return r

    def set_params(self, values: dict):
        items = sorted(values.items(), key=lambda kv: 0 if kv[0] in TIED_PARAMS else 1)
        for chunk in pr.chunk_pairs(items):
            self.ok(pr.SetParam.from_values(chunk))

    def zero_and_run(self, max_ticks: int = 50) -> None:
        """The bench's release: ZERO_CART where the simulated cart stands (the centre), ARM, and tick until
        RUNNING (the simulated hand lets go at that tick); BoardError when RUNNING does not come."""
        self.ok(pr.ZeroCart())
        self.board.tick()
        self.ok(pr.Arm())
        for _ in range(max_ticks):
            if self.board.state_name() == "RUNNING":
                return
            self.board.tick()
        raise BoardError(f"the board did not reach RUNNING (state {self.board.state_name()})")

"""How fast the simulated board runs, and what telemetry costs on the line.

    python -m benchmarks.sim_speed [--seconds 60]

Prints: lockstep speed (simulated seconds per wall second) in the running closed loop with
telemetry at 100 Hz, the telemetry rate the board achieved over its 115200-baud UART, the link
utilisation, and the same speed through a real pseudo-terminal (`pendulum sim --lockstep`
path: serve_pty). Figures, not assertions: quote them, don't test them.
"""

from __future__ import annotations

import argparse
import os
import threading
import time

from host.link import protocol as P
from host.sim_plant import TICK_S, UART_BYTES_PER_TICK, PlantConfig, SimBoard, serve_pty

from .rig import Link, start


def closed_loop_board() -> tuple[SimBoard, Link]:
    """The firmware's default controller RUNNING on the rig model, telemetry at 100 Hz."""
    board, link = start(PlantConfig.from_model("seed002"), {}, theta0=0.01)
    link.ok(P.TelemetryCfg(1))
    return board, link


def lockstep(seconds: float) -> dict:
    board, _ = closed_loop_board()
    decoder = P.StreamDecoder()
    n_ticks = int(seconds / TICK_S)
    t0 = time.perf_counter()
    wire = 0
    frames = 0
    for _ in range(n_ticks):
        board.tick()
        data = board.read()
        wire += len(data)
        frames += sum(1 for f in decoder.feed(data) if f.type == P.MSG["TELEMETRY"])
    wall = time.perf_counter() - t0
    sim = n_ticks * TICK_S
    return {
        "sim_s": sim,
        "wall_s": wall,
        "speed": sim / wall,
        "telemetry_hz": frames / sim,
        "bytes_per_s": wire / sim,
        "utilisation": wire / sim / (UART_BYTES_PER_TICK / TICK_S),
        "frame_bytes": wire / max(frames, 1),
        "decoder_errors": decoder.stats.errors,
        "state": board.state_name(),
    }


def through_pty(seconds: float) -> dict:
    board, _ = closed_loop_board()
    ready = threading.Event()
    path = {}

    def on_ready(p):
        path["p"] = p
        ready.set()

    t0 = time.perf_counter()
    th = threading.Thread(
        target=serve_pty, kwargs=dict(board=board, realtime=False, duration_s=seconds, on_ready=on_ready), daemon=True
    )
    th.start()
    ready.wait(10)
    fd = os.open(path["p"], os.O_RDONLY | os.O_NONBLOCK)
    got = 0
    while th.is_alive():
        try:
            got += len(os.read(fd, 65536))
        except BlockingIOError:
            time.sleep(0.001)
    os.close(fd)
    wall = time.perf_counter() - t0
    return {"sim_s": seconds, "wall_s": wall, "speed": seconds / wall, "bytes_read": got}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sim_speed", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per run (default 60)")
    args = ap.parse_args(argv)
    a = lockstep(args.seconds)
    print(
        f"lockstep, in process: {a['sim_s']:.0f} simulated s in {a['wall_s']:.2f} wall s = "
        f"{a['speed']:.0f}x real time (closed loop RUNNING, telemetry 100 Hz; end state {a['state']})"
    )
    print(
        f"telemetry: {a['telemetry_hz']:.1f} frames/s achieved, {a['frame_bytes']:.1f} bytes per frame on the wire, "
        f"{a['bytes_per_s']:.0f} B/s = {100 * a['utilisation']:.1f} % of 115200 baud 8N1; "
        f"decoder errors {a['decoder_errors']}"
    )
    b = through_pty(args.seconds)
    print(
        f"lockstep through a pty (serve_pty, reader draining): {b['sim_s']:.0f} simulated s in {b['wall_s']:.2f} "
        f"wall s = {b['speed']:.0f}x real time; {b['bytes_read']} bytes read"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

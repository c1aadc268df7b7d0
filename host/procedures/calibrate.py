"""Guided calibration of the rig's sensors and drive direction (``pendulum calibrate``).

The procedure asks a person to do things at the rig (hold the pendulum upright, tilt it, hold a panel jog
button, move the cart) and measures what the board's raw sensors report in TELEMETRY (the Gray code
``gray_raw``, the quadrature count ``quad_count``, the limit-switch and drive flags), so it does not depend
on the calibration it is finding. It finds:

* ``theta_zero_code``: the decoded angle code with the pendulum held upright, averaged over one second
  (100 frames) -- a fraction of a count when the code flickers between neighbours, as it does in a hand;
  the Gray window (``gray_min_code``, ``gray_max_code``) moves with it, keeping its width;
* ``theta_invert``: the sign of the code change when the pendulum is tilted towards +x;
* ``dir_invert`` and ``x_invert``: a jog +x on the panel; the person says whether the cart moved towards +x
  (the drive direction) and the count's change gives the encoder's sign;
* ``x_m_per_count``: the counts between the two limit switches' trip points (jog to each end) and the
  distance between those trip points (given), or the counts over a distance the person measures;
* ``cart_soft_limit``: half the distance between the switches, less a margin;
* finally the person puts the cart in the middle between the switches and the cart is zeroed there.

The person is an :class:`Operator` (the command line's prompts, or a test's simulated hand). Steps that the
host can see finish by themselves (the jog steps end when the count or a switch says so); the others wait
for the operator's confirmation. While the procedure runs, the board's calibration parameters are changed
(the signs as soon as they are known, ``x_m_per_count`` to its minimum during the travel, so that the soft
limit cannot stop a jog before the switch); they are put back when the procedure fails or is interrupted.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field
from typing import Protocol

from host.errors import BoardError, BoardRefused, PendulumError
from host.firmware import defs as fd
from host.link import protocol as P
from host.link.client import Client
from host.files.logfile import gray_to_binary

# Parameters this procedure finds (and writes to its parameter file).
FOUND = (
    "theta_zero_code",
    "theta_invert",
    "gray_min_code",
    "gray_max_code",
    "x_invert",
    "dir_invert",
    "x_m_per_count",
    "cart_soft_limit",
)

FLAG = {name: 1 << i for i, name in enumerate(P.FLAG_NAMES)}
AVERAGE_FRAMES = 100  # one second at 100 Hz
STEADY_FRAMES = 30  # the count unchanged for 0.3 s: the cart is at rest
MIN_TILT_COUNTS = 3  # a tilt the encoder shows clearly (3 codes = 0.8 deg)
MAX_SPREAD_COUNTS = 12  # codes wider than this while "held still": the pendulum moved


class CalibrationError(PendulumError):
    """A step could not be completed; the message says what was seen and what to do."""


class Operator(Protocol):
    """The person at the rig. ``key`` names the step (stable, for scripts and tests); ``text`` says it."""

    def instruct(self, key: str, text: str) -> None:
        """Do this, and return (confirm) when done."""

    def show(self, key: str, text: str) -> None:
        """Do this now; the host watches the board and goes on by itself (returns at once)."""

    def progress(self, key: str, text: str) -> None:
        """A live reading while the host watches (may be ignored)."""

    def ask_yes_no(self, key: str, text: str) -> bool: ...

    def ask_number(self, key: str, text: str) -> float: ...


@dataclass
class Result:
    values: dict  # name -> value, the parameters found (FOUND)
    before: dict  # name -> the board's value before the calibration
    measurements: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def changed(self) -> dict:
        table = fd.params_by_name()
        out = {}
        for n, v in self.values.items():
            b = self.before[n]  # every found parameter was read before
            same = (int(b) == int(v)) if table[n].is_integer else math.isclose(float(b), float(v), rel_tol=1e-6)
            if not same:
                out[n] = (b, v)
        return out


class Calibration:
    """One calibration session on an open, HELLO-checked client whose board is IDLE."""

    def __init__(
        self,
        c: Client,
        operator: Operator,
        switch_distance: float | None = None,
        measure_distance: bool = False,
        soft_margin: float = 0.05,
        centre_tolerance: float = 0.005,
        step_timeout: float = 60.0,
    ):
        if switch_distance is not None and not switch_distance > 0:
            raise ValueError("the distance between the switches must be positive [m]")
        if not soft_margin >= 0:
            raise ValueError("the soft-limit margin must be >= 0 [m]")
        self.c, self.op = c, operator
        self.switch_distance = switch_distance
        self.measure_distance = measure_distance
        self.soft_margin = soft_margin
        self.centre_tolerance = centre_tolerance
        self.step_ticks = int(round(step_timeout / fd.TICK_S))
        self.m: dict = {}
        self.notes: list[str] = []

    # ---- telemetry helpers ------------------------------------------------------------------------
    def _stream(self):
        """Fresh telemetry at 100 Hz (what arrived before is discarded)."""
        self.c.telemetry(0)
        self.c.telemetry(1)
        return self.c.telemetry_frames(idle_timeout=max(2.0, 3 * self.c.timeout))

    def _collect(self, n: int) -> list[P.Telemetry]:
        frames = []
        for t in self._stream():
            frames.append(t)
            if len(frames) >= n:
                break
        self.c.telemetry(0)
        return frames

    def _watch(self, key: str, done, describe, timeout_text: str):
        """Frames until done(frame, history) returns a value (not None); CalibrationError after step_timeout."""
        history: list[P.Telemetry] = []
        start = None
        try:
            for t in self._stream():
                start = t.tick if start is None else start
                history.append(t)
                if len(history) > 400:
                    del history[:200]
                self.op.progress(key, describe(t))
                got = done(t, history)
                if got is not None:
                    return got
                if t.tick - start > self.step_ticks:
                    raise CalibrationError(timeout_text)
        finally:
            try:
                self.c.telemetry(0)
            except BoardError:
                pass
        raise BoardError("telemetry ended")  # pragma: no cover - telemetry_frames never ends by itself

    @staticmethod
    def _steady(history, frames: int = STEADY_FRAMES) -> bool:
        if len(history) < frames:
            return False
        tail = history[-frames:]
        return all(t.quad_count == tail[0].quad_count for t in tail) and not any(
            t.flags & FLAG["drive_enabled"] for t in tail
        )

    def _set(self, values: dict) -> None:
        self.c.set_params(values, rollback=True)

    # ---- the procedure ----------------------------------------------------------------------------
    def run(self) -> Result:
        st = self.c.status()
        if st.state_name != "IDLE":
            raise BoardRefused(
                f"the board is {st.state_name}"
                + (f" (fault {st.fault_name})" if st.fault else "")
                + ": calibrate needs IDLE; "
                + ("pendulum clear first" if st.state_name == "FAULT" else "pendulum disarm first")
            )
        self.before = self.c.get_params(FOUND + ("theta_rad_per_count",))
        touched = False
        try:
            zero, lo, hi = self._angle_zero()
            invert = self._angle_sign(zero)
            # x_m_per_count at its minimum while jogging: |x| stays tiny, so the soft limit (which a wrong
            # calibration or an old zero would place anywhere) cannot refuse a jog; the switches still stop it
            touched = True
            self._set({"x_m_per_count": fd.params_by_name()["x_m_per_count"].min})
            x_invert, dir_invert = self._cart_and_direction()
            self._set({"x_invert": x_invert, "dir_invert": dir_invert})
            trip_neg, trip_pos = self._travel(x_invert)
            mpc, distance = self._metres_per_count(trip_neg, trip_pos)
            soft = self._soft_limit(distance)
            values = {
                "theta_zero_code": round(zero, 3),
                "theta_invert": invert,
                "gray_min_code": lo,
                "gray_max_code": hi,
                "x_invert": x_invert,
                "dir_invert": dir_invert,
                "x_m_per_count": mpc,
                "cart_soft_limit": soft,
            }
            self._set(values)
            touched = False  # the calibration is on the board now: keep it
            self._centre_and_zero(trip_neg, trip_pos, mpc, x_invert)
        except BaseException:
            try:
                self.c.telemetry(0)
                if touched:  # the board's calibration as it was before (the final set was not applied)
                    self._set({n: self.before[n] for n in ("x_invert", "dir_invert", "x_m_per_count")})
            except BoardError:
                pass
            raise
        return Result(values=values, before=dict(self.before), measurements=dict(self.m), notes=list(self.notes))

    def _angle_zero(self) -> tuple[float, int, int]:
        for attempt in range(3):
            self.op.instruct(
                "upright",
                "Hold the pendulum upright and still (check it with a spirit level or a "
                "plumb line), then confirm; keep holding it for a second while the host "
                "averages the angle code.",
            )
            codes = [gray_to_binary(t.gray_raw) for t in self._collect(AVERAGE_FRAMES)]
            if max(codes) == 0 or min(codes) == 255:
                raise CalibrationError(
                    f"the angle encoder reads code {codes[0]} (all lines low or high): is it "
                    "plugged in and powered? (docs/wiring.md: pull-downs make an unplugged "
                    "encoder read 0)"
                )
            spread = max(codes) - min(codes)
            if spread <= MAX_SPREAD_COUNTS:
                break
            self.op.show(
                "upright_moved",
                f"The code moved over {spread} counts while it was measured: hold the pendulum stiller and try again.",
            )
        else:
            raise CalibrationError(
                f"the angle code kept moving ({spread} counts) with the pendulum held upright: "
                "hold it against a fixed upright stop, or check the encoder's coupling"
            )
        zero = statistics.fmean(codes)
        sd = statistics.pstdev(codes)
        # the code is quantised: with no flicker the mean is only known to +-0.5 count
        resolution = sd / math.sqrt(len(codes)) if sd > 0 else 0.5
        half = (int(self.before["gray_max_code"]) - int(self.before["gray_min_code"])) / 2.0
        lo = max(0, int(math.floor(zero - half)))
        hi = min(255, int(math.ceil(zero + half)))
        self.m.update(zero_code=zero, zero_code_sd=sd, zero_code_resolution=resolution, zero_frames=len(codes))
        if sd == 0:
            self.notes.append(
                f"the angle code did not flicker while held upright: theta_zero_code {zero:.1f} is "
                "known to +-0.5 count only (a hand's slight wobble averages finer)"
            )
        return zero, lo, hi

    def _angle_sign(self, zero: float) -> int:
        for attempt in range(3):
            self.op.instruct(
                "tilt_pos",
                "Tilt the pendulum towards +x (towards the rail end marked +x) by 5 to 10 "
                "degrees and hold it there, then confirm.",
            )
            codes = [gray_to_binary(t.gray_raw) for t in self._collect(AVERAGE_FRAMES // 2)]
            delta = statistics.fmean(codes) - zero
            if abs(delta) >= MIN_TILT_COUNTS:
                break
            self.op.show("tilt_small", f"The code changed by only {delta:+.1f} counts: tilt further (5 to 10 degrees).")
        else:
            raise CalibrationError(
                "tilting the pendulum did not change the angle code: is the encoder coupled to the pendulum's shaft?"
            )
        rpc = float(self.before["theta_rad_per_count"])
        self.m.update(tilt_delta_counts=delta, tilt_rad=abs(delta) * rpc)
        return 0 if delta > 0 else 1

    def _cart_and_direction(self) -> tuple[int, int]:
        mpc_guess = float(self.before["x_m_per_count"])
        need = max(50, int(0.02 / mpc_guess))  # about 2 cm by the board's present calibration
        self.op.instruct(
            "jog_ready",
            "The next step jogs the cart a few centimetres towards +x: make sure it is "
            "away from the rail ends (move it by hand if needed: the drive is off), "
            "then confirm.",
        )
        self.op.show("jog_pos", "Hold the panel's jog +x button until the host says release.")
        start: dict[str, int] = {}

        def moved(t, h):
            start.setdefault("count", t.quad_count)
            if t.flags & (FLAG["limit_neg"] | FLAG["limit_pos"]):
                raise CalibrationError(
                    "a limit switch closed during the short jog: start again with the cart away from the rail ends"
                )
            return t.quad_count if abs(t.quad_count - start["count"]) >= need else None

        self._watch(
            "jog_pos",
            moved,
            lambda t: f"count {t.quad_count:+d}, drive {'on' if t.flags & FLAG['drive_enabled'] else 'off'}",
            "no cart movement seen: hold the jog +x button (the board must be IDLE and the VFD powered); "
            "if the drive is on and the count does not change, check the cart encoder's wiring",
        )
        self.op.show("release", "Release the jog button.")
        end = self._watch(
            "release",
            lambda t, h: None if t.flags & FLAG["drive_enabled"] else t.quad_count,
            lambda t: f"count {t.quad_count:+d}",
            "the drive stayed on: release the jog button",
        )
        moved_pos = self.op.ask_yes_no("moved_pos", "Did the cart move towards +x (towards the rail end marked +x)?")
        counts_up = end > start["count"]
        self.m.update(jog_counts=end - start["count"], jog_moved_towards_pos=moved_pos)
        dir_invert = int(self.before["dir_invert"]) if moved_pos else 1 - int(self.before["dir_invert"])
        x_invert = 0 if counts_up == moved_pos else 1
        return x_invert, dir_invert

    def _travel(self, x_invert: int) -> tuple[float, float]:
        """The counts where the -x switch opens and the +x switch closes, on one jog from the -x end to the
        +x end (so both are seen moving the same way, wherever the cart started)."""
        neg, pos = FLAG["limit_neg"], FLAG["limit_pos"]
        self.op.show(
            "to_neg",
            "Hold the panel's jog -x button until the cart stops at the -x end (its limit switch "
            "trips and the drive stops by itself), then release it.",
        )

        def at_neg(t, h):
            # the firmware itself ends a jog whose far switch closes (FAULT LIMIT_SWITCH, braked to rest)
            if t.flags & pos and (t.flags & FLAG["drive_enabled"] or t.faulted):
                raise CalibrationError(
                    "jogging towards -x, the +x limit switch closed: the switches are swapped "
                    "(docs/wiring.md: pin 37 at -x, pin 36 at +x)"
                )
            return t.quad_count if t.flags & neg and self._steady(h) else None

        self._watch(
            "to_neg",
            at_neg,
            lambda t: f"count {t.quad_count:+d}, -x switch {'closed' if t.flags & neg else 'open'}",
            "the -x limit switch did not close: hold jog -x until the cart reaches the end; if it did "
            "reach it, check the switch (normally closed, docs/wiring.md)",
        )
        self.op.show(
            "to_pos",
            "Now hold the panel's jog +x button until the cart stops at the +x end (its switch "
            "trips), then release it.",
        )
        trip: dict = {}

        def at_pos(t, h):
            if len(h) >= 2:
                prev = h[-2]
                if "neg" not in trip and prev.flags & neg and not t.flags & neg:
                    trip["neg"] = (prev.quad_count + t.quad_count) / 2.0  # it opened between the two ticks
                if "pos" not in trip and t.flags & pos and not prev.flags & pos:
                    if "neg" not in trip:
                        raise CalibrationError(
                            "the +x switch closed before the -x switch opened: the switches "
                            "are swapped or one is stuck closed (docs/wiring.md)"
                        )
                    trip["pos"] = (prev.quad_count + t.quad_count) / 2.0
            return (trip["neg"], trip["pos"]) if "pos" in trip and self._steady(h) else None

        trip_neg, trip_pos = self._watch(
            "to_pos",
            at_pos,
            lambda t: (
                f"count {t.quad_count:+d}, switches -x "
                f"{'closed' if t.flags & neg else 'open'} +x {'closed' if t.flags & pos else 'open'}"
            ),
            "the +x limit switch did not close: hold jog +x until the cart reaches the end; if it did reach it, "
            "check the switch (normally closed, docs/wiring.md)",
        )
        if (trip_pos > trip_neg) != (x_invert == 0):
            raise CalibrationError(
                "the counts between the switches disagree with the short jog's sign: the cart "
                "encoder is losing counts or its channels are intermittent; check its wiring"
            )
        self.m.update(trip_neg_count=trip_neg, trip_pos_count=trip_pos, switch_counts=abs(trip_pos - trip_neg))
        return trip_neg, trip_pos

    def _metres_per_count(self, trip_neg: float, trip_pos: float) -> tuple[float, float]:
        counts = abs(trip_pos - trip_neg)
        table = fd.params_by_name()["x_m_per_count"]
        if self.measure_distance:
            self.op.instruct(
                "mark",
                "The cart is at the +x end: mark its position on the rail (a pencil line at "
                "one edge of the cart), then confirm.",
            )
            a = self._collect(5)[-1].quad_count
            self.op.instruct(
                "move",
                "Jog -x (or push the cart by hand) at least 30 cm, stop it, mark its position again and confirm.",
            )
            b = self._collect(5)[-1].quad_count
            d = self.op.ask_number("measured", "How far did the cart move between the two marks [m]?")
            if not d > 0 or abs(b - a) < 100:
                raise CalibrationError("the measured move is too short (or not positive): move at least 30 cm")
            mpc = d / abs(b - a)
            distance = counts * mpc
            self.m.update(measured_m=d, measured_counts=abs(b - a))
        else:
            given = self.switch_distance
            if given is not None:
                distance = given
            else:
                distance = self.op.ask_number(
                    "switch_distance",
                    "Distance between the two limit switches' trip "
                    "points [m] (the cart's travel from where one "
                    "switch clicks to where the other does)?",
                )
            if not distance > 0:
                raise CalibrationError("the distance between the switches must be positive [m]")
            mpc = distance / counts
        if not table.min <= mpc <= table.max:
            raise CalibrationError(
                f"{mpc:.4g} m per count is outside the firmware's range [{table.min:g}, "
                f"{table.max:g}]: check the distance given and the encoder"
            )
        self.m.update(x_m_per_count=mpc, switch_distance_m=distance)
        return mpc, distance

    def _soft_limit(self, distance: float) -> float:
        table = fd.params_by_name()["cart_soft_limit"]
        soft = min(table.max, distance / 2.0 - self.soft_margin)
        if soft < max(table.min, 0.05):
            raise CalibrationError(
                f"the switches are {distance:.3f} m apart: with a margin of {self.soft_margin:g} m "
                "that leaves no travel for the loop"
            )
        self.m.update(cart_soft_limit=soft)
        return round(soft, 4)

    def _centre_and_zero(self, trip_neg: float, trip_pos: float, mpc: float, x_invert: int) -> None:
        mid = (trip_neg + trip_pos) / 2.0
        sign = -1.0 if x_invert else 1.0
        tol = self.centre_tolerance

        def offset(t) -> float:
            return (t.quad_count - mid) * mpc * sign

        self.op.show(
            "centre",
            "Move the cart to the middle between the switches (jog, or push it by hand with the "
            f"drive off) until the offset shown is within +-{tol * 1000:.0f} mm, "
            "and leave it there.",
        )
        self._watch(
            "centre",
            lambda t, h: t if self._steady(h, 50) and abs(offset(t)) <= tol else None,
            lambda t: f"offset from the middle {offset(t) * 1000:+7.1f} mm",
            "the cart did not come to rest in the middle: move it there and let go",
        )
        self.c.zero_cart()
        last = self._collect(3)[-1]
        self.m.update(centre_offset_m=offset(last), x_after_zero=last.x)


def parameter_file_header(result: Result, port: str) -> list[str]:
    m = result.measurements
    lines = [
        f"pendulum calibrate on {port}",
        f"theta_zero_code: mean of {m.get('zero_frames')} codes held upright, sd {m.get('zero_code_sd', 0):.2f}, "
        f"+-{m.get('zero_code_resolution', 0):.2f} count",
        f"x_m_per_count: {m.get('switch_counts', 0):.0f} counts over {m.get('switch_distance_m', 0):.4f} m "
        "between the limit switches' trip points",
        "flash with: pendulum flash --port PORT THIS_FILE --save",
    ]
    return lines + result.notes

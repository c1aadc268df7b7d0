"""``pendulum commission``: from a blank (or calibrated, or half-commissioned) board to a validated, saved design.

The steps, each recorded in ``DIR/commission.json`` when it completes, so that a second run resumes after
the last completed step (the logs, the identified model and the design are files in DIR):

1. ``check``: HELLO, the board IDLE (a blank EEPROM's PARAMS_INVALID acknowledged); for a VFD the drive
   told it is a speed drive at its nominal full scale and deceleration ramp;
2. ``calibrate``: the guided calibration (host.procedures.calibrate), saved to EEPROM; skipped with
   ``calibrated=True`` (the board was calibrated before);
3. ``first_fall``: one fall test from 0.01 rad (less with a narrow encoder window) measures omega
   (no controller: the drive is off);
4. ``breakaway`` (force drives): a staircase of short steps with the pendulum held finds the command at
   which the cart breaks away and the drive's full-scale acceleration;
5. ``experiments``: falls, released chirps and the drive's chirps planned from those
   (host.commission.plan), the cart brought back to the middle before each (watched live);
6. ``identify``: the model from the logs (host.identify), the moving mass only if given (``cart_mass``);
7. ``design``: ``pendulum gains``' design for the identified model with its reach sweep;
8. ``first_run``: the loop closed for 20 s of board time at reduced u_max and soft limit, the person
   letting go when the board goes RUNNING;
9. ``validate``: the run's peaks against the targets and the model's short-term prediction of it
   (host.identify.validate.verdict);
10. ``save``: the design at its full limits flashed and saved to EEPROM.

The person is an operator (host.procedures.calibrate.Operator plus :meth:`CommissionOperator.hold`): the command
line's prompts, or the simulated person of host.simulation.person, who does what each prompt says on the
simulated rig; so the tests run the procedure a user runs.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from host.commission import plan
from host.errors import BoardError, PendulumError
from host.firmware import defs as fd
from host.files import logfile
from host.procedures import excite
from host.procedures.calibrate import Calibration, Operator
from host.link.client import Client
from host.procedures.session import flash, record

STEPS = (
    "check",
    "calibrate",
    "first_fall",
    "breakaway",
    "experiments",
    "identify",
    "design",
    "first_run",
    "validate",
    "save",
)
STATE_FILE = "commission.json"
FIRST_FALL_THETA0 = 0.01  # rad at most: the first fall only measures omega
FIRST_RUN_S = 20.0  # s of board time closed loop
SETTLE_S = 5.0  # s: the first run's peaks are taken after this
HOLD_THETA = 0.003  # rad: "upright" in a hand, for the first run's release
TARGET_THETA = 0.005  # rad: the designed loop's peak |theta| (issue 20)
TARGET_X = 0.07  # m: its peak |x|
CENTRE_TOLERANCE_M = 0.005  # m: the cart "in the middle" before an experiment
CENTRE_STILL_FRAMES = 20  # frames (0.2 s) at rest there
CENTRE_TIMEOUT_S = 120.0  # s of board time for the person to bring it


class CommissionError(PendulumError):
    """A step could not be completed; the message says what was seen and what to do."""


class CommissionOperator(Operator, Protocol):
    def hold(self, key: str, theta: float, text: str, let_go: str) -> None:
        """Hold the pendulum at ``theta`` [rad] from upright (towards +x positive) and confirm; ``let_go`` is
        when to let it go: ``fall`` (when the board starts the fall), ``excite`` (when the cart starts to
        move), ``running`` (when the board goes RUNNING) or ``never`` (hold it throughout)."""


@dataclass
class Options:
    kind: str = "force"  # the drive: force or vfd
    base: str = "seed002"  # the base model (what the experiments cannot determine)
    cart_mass: float | None = None  # kg, the moving mass (cart and pendulum), for newtons
    switch_distance: float | None = None  # m, for the calibration (asked when None)
    calibrated: bool = False  # the board is calibrated already: skip that step
    vfd_full_scale: float = 1.0  # m/s at DAC code 4095, the drive's nominal (VFD)
    brake_decel: float = 1.0  # m/s^2, the VFD's deceleration ramp (no larger than its manual's)
    name: str = "commissioned"
    theta_rad_per_count: float | None = None  # the angle encoder's resolution, when not the default
    jog_dac_code: int | None = None  # the panel jog's DAC code, when the default does not move the cart
    poll_s: float = 0.2  # s between STATUS polls while homing (0 for a lockstep board)


class Commission:
    """One commissioning session in ``workdir`` on an open client; :meth:`run` does the steps not yet done."""

    def __init__(
        self,
        c: Client,
        op: CommissionOperator,
        workdir: str | Path,
        options: Options | None = None,
        say: Callable[[str], None] | None = None,
    ):
        self.c, self.op = c, op
        self.dir = Path(workdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.o = options or Options()
        if self.o.kind not in ("force", "vfd"):
            raise ValueError(f"kind must be force or vfd, got {self.o.kind!r}")
        self.say = say or (lambda text: None)
        self.state = self._load_state()

    # ---- state -----------------------------------------------------------------------------------
    @property
    def state_path(self) -> Path:
        return self.dir / STATE_FILE

    def _load_state(self) -> dict:
        if self.state_path.exists():
            state = json.loads(self.state_path.read_text())
            if state.get("options", {}).get("kind", self.o.kind) != self.o.kind:
                raise CommissionError(
                    f"{self.state_path} is a commissioning of a {state['options']['kind']} "
                    f"drive: use another directory, or the same --actuator"
                )
            return state
        return {"version": 1, "options": self.o.__dict__, "done": {}}

    def _save_state(self) -> None:
        self.state_path.write_text(json.dumps(self.state, indent=1, default=float))

    def done(self, step: str) -> dict | None:
        return self.state["done"].get(step)

    def result(self, step: str) -> dict:
        """The recorded result of a step a later one needs (run() does them in order)."""
        r = self.done(step)
        if r is None:
            raise CommissionError(f"step {step} has not been done: run pendulum commission again (it resumes there)")
        return r

    def run(self) -> dict:
        for i, step in enumerate(STEPS, 1):
            if self.done(step) is not None:
                self.say(f"[{i}/{len(STEPS)}] {step}: done before ({self.state_path.name}), skipped")
                continue
            self.say(f"[{i}/{len(STEPS)}] {step}")
            result = getattr(self, "_" + step)()
            self.state["done"][step] = result
            self._save_state()
        return self.report()

    def report(self) -> dict:
        d = self.state["done"]
        return {"dir": str(self.dir), "steps_done": [s for s in STEPS if s in d], **{s: d[s] for s in d}}

    # ---- helpers -----------------------------------------------------------------------------------
    def _params(self, *names) -> dict:
        return self.c.get_params(names)

    def _idle(self) -> None:
        st = self.c.status()
        if st.state_name == "FAULT":
            self.c.clear_fault()
            st = self.c.status()
        if st.state_name != "IDLE":
            raise CommissionError(
                f"the board is {st.state_name}: it must be IDLE to go on (pendulum disarm or "
                "pendulum clear), then run pendulum commission again: it resumes here"
            )

    def _home(self) -> None:
        """The cart back to the middle by the person (a jog or by hand), watched live: homing would need its
        speed loop tuned for a rig not yet identified. The cart stays referenced (its encoder counts on)."""
        self._idle()
        self.op.show(
            "centre_cart",
            f"bring the cart to the middle of the rail (jog or by hand) until x reads "
            f"0 +- {CENTRE_TOLERANCE_M * 1000:.0f} mm, and leave it there",
        )
        still = 0
        self.c.telemetry(0)
        self.c.telemetry(1)
        try:
            for n, t in enumerate(self.c.telemetry_frames(idle_timeout=max(2.0, 3 * self.c.timeout))):
                self.op.progress("centre_cart", f"x {t.x * 1000:+.1f} mm")
                inside = abs(t.x) <= CENTRE_TOLERANCE_M and abs(t.xdot) < 0.005
                still = still + 1 if inside else 0
                if still >= CENTRE_STILL_FRAMES:
                    return
                if n * fd.TICK_S > CENTRE_TIMEOUT_S:
                    raise CommissionError(
                        f"the cart did not come to rest within {CENTRE_TOLERANCE_M * 1000:.0f} mm "
                        f"of the middle in {CENTRE_TIMEOUT_S:g} s (x {t.x * 1000:+.1f} mm): bring it "
                        "there and run pendulum commission again"
                    )
        finally:
            try:
                self.c.telemetry(0)
            except BoardError:
                pass

    def _excite(self, ex: plan.Excitation) -> Path:
        """One experiment: home, hold the pendulum as it needs, run it, log it to DIR/NAME.csv."""
        self._home()
        restore = None
        if ex.angle_limit is not None:
            restore = self._params("angle_limit")
            self.c.set_params({"angle_limit": ex.angle_limit})
        if ex.signal == "fall":
            let_go, what = "fall", "let it go when the board starts the fall (the FALL state)"
        elif ex.released:
            let_go, what = "excite", "let it go as soon as the cart starts to move"
        else:
            let_go, what = "never", "keep holding it upright while the cart moves"
        deg = math.degrees(ex.theta0)
        self.op.hold(
            ex.name,
            ex.theta0,
            f"hold the pendulum at {ex.theta0:+.4f} rad ({deg:+.2f} deg; + leans towards +x) from upright; {what}",
            let_go,
        )
        path = self.dir / f"{ex.name}.csv"
        try:
            rep = excite.run(self.c, str(path), ex.signal, ex.amplitude, ex.duration, ex.f_start, ex.f_end)
        finally:
            self.op.instruct("catch", "catch the pendulum and bring it upright again")
            if restore is not None:
                self._idle()
                self.c.set_params(restore)
        if rep.get("fault") and rep["fault"] != "NONE":
            self.say(f"  {ex.name}: ended in {rep['ended_in']} {rep['fault']}")
        self.rig_seconds(rep["experiment_s"])
        return path

    def rig_seconds(self, s: float) -> None:
        self.state["rig_seconds"] = round(self.state.get("rig_seconds", 0.0) + float(s), 3)

    # ---- the steps ---------------------------------------------------------------------------------
    def _check(self) -> dict:
        info = self.c.hello()
        self._idle()
        out: dict = {"firmware_version": info.firmware_version, "param_table_hash": f"0x{info.param_table_hash:04X}"}
        if self.o.jog_dac_code is not None:
            self.c.set_params({"jog_dac_code": self.o.jog_dac_code})
            out["jog_dac_code"] = self.o.jog_dac_code
        if self.o.theta_rad_per_count is not None:
            self.c.set_params({"theta_rad_per_count": self.o.theta_rad_per_count})
            out["theta_rad_per_count"] = self.o.theta_rad_per_count
        if self.o.kind == "vfd":
            values: dict[str | int, float] = {
                "drive_kind": 1,
                "brake_decel": self.o.brake_decel,
                "u_full_scale": self.o.vfd_full_scale,
                "u_max": self.o.vfd_full_scale,
            }
            self.c.set_params(values)
            out["vfd"] = values
        return out

    def _calibrate(self) -> dict:
        if self.o.calibrated:
            return {"skipped": "the board was calibrated before (--calibrated)"}
        res = Calibration(self.c, self.op, switch_distance=self.o.switch_distance).run()
        self.c.save()
        return {"values": res.values, "notes": res.notes}

    def _angle_window(self) -> float:
        """The largest |theta| the angle encoder's Gray window can show [rad] (its codes either side of the
        zero times the resolution), and angle_limit brought inside 0.9 of it: a finer encoder than seed 002's
        sees less than the default 0.3 rad, and a fall would never reach the limit."""
        p = self._params("gray_min_code", "gray_max_code", "theta_zero_code", "theta_rad_per_count", "angle_limit")
        counts = min(
            float(p["theta_zero_code"]) - float(p["gray_min_code"]),
            float(p["gray_max_code"]) - float(p["theta_zero_code"]),
        )
        window = counts * float(p["theta_rad_per_count"])
        if float(p["angle_limit"]) > 0.9 * window:
            self.c.set_params({"angle_limit": 0.9 * window})
            self.say(
                f"  angle_limit {float(p['angle_limit']):g} -> {0.9 * window:.4g} rad: the encoder's window shows "
                f"+-{window:.4g} rad"
            )
        return window

    def _first_fall(self) -> dict:
        from host.identify import experiments as ex, fit

        window = self._angle_window()
        p = self._params("theta_rad_per_count", "angle_limit")
        # small enough that a short pendulum's fall lasts long enough to fit, at least three counts
        theta0 = max(3.0 * float(p["theta_rad_per_count"]), min(FIRST_FALL_THETA0, 0.1 * float(p["angle_limit"])))
        path = self._excite(
            plan.Excitation("fall0", "fall", duration=plan.FALL_DURATION_S, theta0=theta0, released=True)
        )
        base = self._base()
        try:
            falls = ex.load(path, want="fall")
            r = fit.fit_fall(falls[:1], base.params["g"])
        except PendulumError as e:
            raise CommissionError(
                f"the first fall could not be fitted ({e}); hold the pendulum still at the "
                "angle asked, let go when the board says FALL, and run pendulum commission "
                "again"
            ) from None
        omega = r.estimates["omega"].value if "omega" in r.estimates else math.sqrt(base.params["g"] / r.raw["L"])
        self.say(f"  omega {omega:.3f} rad/s (L = {base.params['g'] / omega**2:.3f} m)")
        return {"omega": omega, "L": base.params["g"] / omega**2, "log": str(path), "angle_window": window}

    def _base(self):
        from host.model.catalog import load_model

        return load_model(self.o.base)

    def _staircase_step(self, n: float, u_full: float, k: int) -> float:
        """One step of the staircase: the cart's travel [m] over BREAKAWAY_STEP_S at command fraction n."""
        path = self._excite(plan.Excitation(f"breakaway{k}", "step", n * u_full, plan.BREAKAWAY_STEP_S))
        _, _, cols = logfile.read(str(path))
        x = cols["x_raw"][np.asarray(cols["state_name"]) == "EXCITE"].astype(float)
        return float(np.ptp(x)) if x.size else 0.0

    def _breakaway(self) -> dict:
        if self.o.kind == "vfd":
            return {"skipped": "a VFD imposes the cart's speed: no breakaway"}
        u_full = float(self._params("u_full_scale")["u_full_scale"])
        T = plan.BREAKAWAY_STEP_S
        for k, n in enumerate(plan.BREAKAWAY_STEPS):
            travel = self._staircase_step(n, u_full, k)
            self.say(f"  step {n:.3f} of full scale: the cart moved {travel * 1000:.1f} mm")
            if travel >= plan.BREAKAWAY_TRAVEL_M:
                break
        else:
            raise CommissionError(
                f"the cart did not move at {plan.BREAKAWAY_STEPS[-1]:.2f} of full scale: check the "
                "drive's enable and wiring (docs/commissioning.md step 2)"
            )
        # a second point at twice the command: the net acceleration is a_full (n - n_break), two points give both
        a1 = 2.0 * travel / T**2
        travel2 = self._staircase_step(2.0 * n, u_full, len(plan.BREAKAWAY_STEPS))
        a2 = 2.0 * travel2 / T**2
        accel_full = max((a2 - a1) / n, 1e-3)
        breakaway = max(0.0, min(n, n - a1 / accel_full))
        self.say(f"  breakaway at {breakaway:.3f} of full scale; full-scale acceleration {accel_full:.3g} m/s^2")
        return {"breakaway": breakaway, "accel_full": accel_full}

    def _experiments(self) -> dict:
        omega = self.result("first_fall")["omega"]
        p = self._params("theta_rad_per_count", "angle_limit", "u_full_scale")
        table = fd.params_by_name()
        b = self.done("breakaway") or {}
        exps = plan.experiments(
            self.o.kind,
            omega,
            float(p["theta_rad_per_count"]),
            float(p["u_full_scale"]),
            b.get("accel_full"),
            b.get("breakaway", 0.0),
            float(p["angle_limit"]),
            min(table["angle_limit"].max, 0.9 * self.result("first_fall")["angle_window"]),
        )
        logs = []
        for e in exps:
            self.say(
                f"  {e.name}: {e.signal}"
                + (f" {e.amplitude:.3g} for {e.duration:g} s" if e.signal != "fall" else f" from {e.theta0:+.4f} rad")
                + (f", {e.f_start:.2g}-{e.f_end:.2g} Hz" if e.signal == "chirp" else "")
            )
            logs.append(str(self._excite(e)))
        self._home()
        return {"plan": [e.as_dict() for e in exps], "logs": logs}

    def _identify(self) -> dict:
        from host.identify import build, experiments as ex, fit
        from host.model.plant import model_to_toml

        base = self._base()
        # the first fall is a fall like the others: left out, the damping's fit leans on fewer falls and can see a
        # pivot damping that is the angle's noise (long_6m: L -4.3 % with a damping 2.3 sigma from 0)
        first = self.result("first_fall").get("log")
        logs = [*([first] if first else []), *self.result("experiments")["logs"]]
        exps = []
        for path in logs:
            try:
                exps += [e for e in ex.load(path) if e.kind in ("fall", "excite")]
            except PendulumError as e:
                self.say(f"  not used: {e}")
        falls = [e for e in exps if e.kind == "fall"]
        excites = [e for e in exps if e.kind == "excite"]
        if not falls or not excites:
            raise CommissionError(
                "too few usable experiments to identify the rig (see the lines above): run "
                "pendulum commission again from the experiments step (--redo experiments)"
            )
        pend = fit.fit_fall(falls, base.params["g"], base.effective_length())
        act = fit.fit_vfd(excites) if self.o.kind == "vfd" else fit.fit_force(excites)
        sensors = self._params("x_m_per_count", "theta_rad_per_count")
        model, comments, notes = build.identified_model(
            base, pend, act, self.o.kind, self.o.name, sensors, moving_mass=self.o.cart_mass
        )
        path = self.dir / "rig_id.toml"
        path.write_text(model_to_toml(model, comments, f"identified by pendulum commission from {len(logs)} logs"))
        est = {k: {n: v.as_dict() for n, v in r.estimates.items()} for k, r in (("pendulum", pend), ("actuator", act))}
        self.say(f"  L {pend.estimates['L'].text()}; " + "; ".join(f"{n} {v.text()}" for n, v in act.estimates.items()))
        return {"model": str(path), "estimates": est, "notes": notes, "used": [e.name for e in exps]}

    def _design(self) -> dict:
        from host.analysis import reach
        from host.gains import CATCH_OFF, WIDE_CATCH_THETA, design, firmware_params
        from host.files import paramfile
        from host.model.catalog import load_model
        from host.sim_plant import PlantConfig

        model = load_model(self.result("identify")["model"])
        d = design(model)
        # the sweep runs at this board's limits (a narrow encoder window lowers angle_limit, calibration sets the
        # soft limit), so the window it writes is one this board accepts
        limits = self._params("angle_limit", "cart_soft_limit", "rail_switch_x", "soft_limit_margin")
        values = {**firmware_params(d), **limits}
        capture = reach.capture_settings(
            PlantConfig.from_model(model), values, WIDE_CATCH_THETA if d.catch is not None else None, CATCH_OFF
        )
        if capture.capture_reach <= 0:
            raise CommissionError(
                "the design for the identified model recovers no release on its simulated board: "
                "the model is wrong or the drive too weak; check the logs and the identified "
                "model (rig_id.toml), then run pendulum commission again from the design"
            )
        values.update(capture.values(CATCH_OFF, WIDE_CATCH_THETA))
        path = self.dir / "gains.toml"
        paramfile.write(path, values, [f"pendulum commission: design for {model.name}"])
        self.say(f"  reach {capture.capture_reach:g} rad, capture_window {capture.capture_window:g} rad")
        return {"gains": str(path), "reach": capture.capture_reach, "K": [float(k) for k in np.ravel(d.K)[:4]]}

    def _design_values(self) -> dict:
        from host.files import paramfile

        return paramfile.read(self.result("design")["gains"])

    def _first_run(self) -> dict:
        values = self._design_values()
        soft = float(self._params("cart_soft_limit")["cart_soft_limit"])
        reduced = plan.first_run_limits(float(values["u_max"]), soft)
        self._home()
        flash(self.c, {**values, **reduced})
        self.op.hold(
            "first_run",
            HOLD_THETA,
            "hold the pendulum upright and still; let it go when the board goes RUNNING (the RUNNING lamp)",
            "running",
        )
        path = self.dir / "first_run.csv"
        self.c.arm()
        try:
            summary = record(self.c, str(path), None, frames=int(round(FIRST_RUN_S / fd.TICK_S)))
        finally:
            st = self.c.status()
            if st.state_name in ("ARMED", "RUNNING"):
                self.c.disarm()
            self.op.instruct("catch", "catch the pendulum")
            self._idle()
            self.c.set_params({"cart_soft_limit": soft})
        _, _, cols = logfile.read(str(path))
        states = np.asarray(cols["state_name"])
        t = cols["t_s"] - cols["t_s"][0]
        run = states == "RUNNING"
        late = run & (t >= SETTLE_S + (t[run][0] if run.any() else 0.0))
        peak_theta = float(np.max(np.abs(cols["theta"][late]))) if late.any() else math.inf
        peak_x = float(np.max(np.abs(cols["x"][late]))) if late.any() else math.inf
        self.say(
            f"  {np.sum(run) * fd.TICK_S:.1f} s RUNNING; after {SETTLE_S:g} s peak |theta| {peak_theta:.4f} rad, "
            f"peak |x| {peak_x:.3f} m"
        )
        return {
            "log": str(path),
            "running_s": float(np.sum(run) * fd.TICK_S),
            "peak_theta": peak_theta,
            "peak_x": peak_x,
            "limits": reduced,
            "summary": {k: summary.get(k) for k in ("frames", "dropped")},
        }

    def _validate(self) -> dict:
        from host.identify import experiments as ex, validate
        from host.model.catalog import load_model

        run = self.result("first_run")
        model = load_model(self.result("identify")["model"])
        horizon = validate.horizon_for_omega(self.result("first_fall")["omega"])
        problems = []
        if run["running_s"] < FIRST_RUN_S - 1.0:
            problems.append(f"the loop ran {run['running_s']:.1f} s of {FIRST_RUN_S:g}")
        if run["peak_theta"] > TARGET_THETA:
            problems.append(f"peak |theta| {run['peak_theta']:.4f} rad > {TARGET_THETA:g}")
        if run["peak_x"] > TARGET_X:
            problems.append(f"peak |x| {run['peak_x']:.3f} m > {TARGET_X:g}")
        fits = {}
        try:
            v = validate.replay(model, ex.load(run["log"], want="closed_loop")[0], horizon)
            good, why = validate.verdict(v)
            fits = {
                "horizon_s": horizon,
                "theta_fit_percent": v.theta.fit_percent,
                "x_fit_percent": v.x.fit_percent,
                "theta_rms_error": v.theta.rms,
                "x_rms_error": v.x.rms,
                "model_verdict": "GOOD" if good else "POOR",
            }
            problems += [f"the model: {w}" for w in why]
        except PendulumError as e:
            problems.append(f"no prediction: {e}")
        verdict = "PASS" if not problems else "FAIL"
        self.say(
            f"  verdict {verdict}"
            + (": " + "; ".join(problems) if problems else "")
            + (
                f" (model prediction over {horizon:.2f} s: theta {fits['theta_fit_percent']:.0f} %, "
                f"x {fits['x_fit_percent']:.0f} %)"
                if fits
                else ""
            )
        )
        if problems:
            # not recorded as done: a rerun repeats the first run (after the cause was fixed)
            self.state["done"].pop("first_run", None)
            self._save_state()
            raise CommissionError(
                "the first closed-loop run did not meet the targets ("
                + "; ".join(problems)
                + "): nothing was saved; look at "
                + run["log"]
                + " (pendulum plot), and run "
                "pendulum commission again (it repeats the first run), or --redo experiments"
            )
        return {"verdict": verdict, **fits}

    def _save(self) -> dict:
        values = self._design_values()
        self._idle()
        rep = flash(self.c, values, save=True)
        self.say(f"  the design is on the board and saved ({rep['written']} parameters)")
        return {"saved": True, "written": rep["written"]}

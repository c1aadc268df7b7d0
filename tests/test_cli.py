"""The pendulum CLI: JSON contract, parameter files, one-line errors with exit code 2."""

import json
import subprocess
import sys

import pytest

from host import bench
from host.files import paramfile
from host.firmware.defs import params_by_name


def run(capsys, *argv):
    rc = bench.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_default_gains_json(capsys):
    rc, out, err = run(capsys, "gains", "--json")
    assert rc == 0
    d = json.loads(out)
    assert d["method"] == "dlqr" and d["model"] == "seed002"
    assert d["state_order"] == ["x", "xdot", "theta", "thetadot"]
    assert len(d["K"]) == 4 and all(len(p) == 2 for p in d["closed_loop_poles"])
    assert d["observer"]["kind"] == "kalman" and len(d["observer"]["L"]) == 4
    assert "saturation_check" in d


def test_seed000_cli_reproduces(capsys):
    # the paper's gains; the reach sweep (800 releases on this model) is not what is checked here
    rc, out, _ = run(
        capsys,
        "gains",
        "--model",
        "seed000",
        "--method",
        "ackermann",
        "--poles=-1+1.732j,-1-1.732j,-5,-5",
        "--json",
        "--no-reach",
    )
    assert rc == 0
    assert json.loads(out)["K"] == pytest.approx([-10.193, -9.174, -74.697, -16.587], abs=6e-4)


def test_seed001_cli_native_order(capsys):
    rc, out, _ = run(
        capsys,
        "gains",
        "--model",
        "seed001",
        "--method",
        "lqr",
        "--q",
        "1,1,1,1",
        "--r",
        "1",
        "--native-order",
        "--json",
        "--observer",
        "none",
    )
    d = json.loads(out)
    assert d["K_native"] == pytest.approx([-1.0000, 37.3134, -2.4280, 9.2684], abs=1e-4)
    assert d["native_state_order"] == ["x", "phi", "xdot", "phidot"]


def test_gains_out_writes_valid_param_file(capsys, tmp_path):
    f = tmp_path / "rig.toml"
    rc, out, _ = run(capsys, "gains", "--out", str(f))
    assert rc == 0 and f.exists()
    text = f.read_text()
    assert text.startswith("# pendulum gains parameter file") and "method: dlqr" in text
    vals = paramfile.read(f)
    table = params_by_name()
    assert set(vals) <= set(table) and vals["estimator"] == 1
    assert {"k_x", "k_thetadot", "obs_a33", "obs_b3", "obs_l31"} <= set(vals)
    rc, out, _ = run(capsys, "params", "--check", str(f))
    assert rc == 0


def test_gains_writes_the_swept_reach_and_no_reach_leaves_the_defaults(capsys, tmp_path):
    """docs/commissioning.md: capture_reach is the sweep's reach, capture_window 0.9 of it on the 0.0005 rad
    grid, the wide catch on only where its sweep reaches further; --no-reach writes none of the three."""
    f = tmp_path / "rig.toml"
    rc, out, _ = run(capsys, "gains", "--json", "--out", str(f))
    assert rc == 0
    reach = json.loads(out)["reach"]
    vals = paramfile.read(f)
    assert vals["capture_reach"] == reach["capture_reach"] == reach["wide_catch_off"]["reach"]
    # the first failure lies just above the reach: the sweep stopped at an edge, not at its grid's end
    assert 0 < reach["wide_catch_off"]["first_failure"]["theta0"] - vals["capture_reach"] <= 0.0005
    assert vals["capture_window"] <= 0.9 * vals["capture_reach"] + 1e-9
    assert vals["capture_window"] > 0.9 * vals["capture_reach"] - 0.0005
    assert round(vals["capture_window"] / 0.0005, 6) == round(vals["capture_window"] / 0.0005)
    assert reach["wide_catch_on"]["reach"] < reach["wide_catch_off"]["reach"]  # seed002: written off
    assert vals["catch_wide_theta"] == 1.0
    g = tmp_path / "noreach.toml"
    rc, out, _ = run(capsys, "gains", "--no-reach", "--out", str(g))
    assert rc == 0 and "not swept (--no-reach)" in out
    assert not {"capture_reach", "capture_window"} & set(paramfile.read(g))


@pytest.mark.parametrize(
    "line, msg",
    [
        ("k_x = 1e9", "parameter k_x = 1e+09 is outside its range"),
        ("estimator = 2", "parameter estimator = 2 is outside its range [0, 1]"),
        ("estimator = 0.5", "estimator: U8 needs an integer"),
        ("no_such = 1.0", "unknown parameter 'no_such'"),
        ("obs_a00 = nan", "not a finite number"),
    ],
)
def test_out_of_range_param_file_rejected(capsys, tmp_path, line, msg):
    f = tmp_path / "bad.toml"
    f.write_text("# header\nk_xdot = -1.0\n" + line + "\n")
    with pytest.raises(paramfile.ParamFileError, match=msg.replace("[", r"\[").replace("+", r"\+")):
        paramfile.read(f)
    rc, out, err = run(capsys, "params", "--check", str(f))
    assert rc == 2 and err.count("\n") == 1 and "error:" in err


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["gains", "--model", "nope"], "no model 'nope'"),
        (["gains", "--method", "place"], "needs --poles"),
        (["gains", "--model", "seed000", "--method", "place", "--poles=-1+1.732j,-1-1.732j,-5,-5"], "repeated pole"),
        (["gains", "--method", "ackermann", "--poles=-1,-2,-3"], "need 4 poles"),
        (["gains", "--q", "1,1,1"], "expected 4 numbers"),
        (["gains", "--q", "1,1,1,1"], "give both --q and --r"),
        (["gains", "--delay", "--out", "x.toml"], "5 gains"),
        (["status", "--port", "/nonexistent/tty"], "cannot open /nonexistent/tty: no such port; check --port"),
    ],
)
def test_user_errors_are_one_line_exit_2(capsys, argv, msg):
    rc, out, err = run(capsys, *argv)
    assert rc == 2
    assert msg in err and err.count("\n") == 1 and "Traceback" not in err


def test_negative_mass_model_file_cli(capsys, tmp_path):
    f = tmp_path / "neg.toml"
    f.write_text(
        '[model]\nkind = "cart_pendulum"\n[parameters]\nM = -1.0\nm = 0.1\nl = 0.5\nI = 0.0\nb = 0.0\ng = 9.81\n'
    )
    rc, _, err = run(capsys, "gains", "--model", str(f))
    assert rc == 2 and "parameter M must be positive" in err


def test_console_entry_point_runs_as_a_process():
    r = subprocess.run(
        [sys.executable, "-m", "host.bench", "gains", "--model", "bogus"], capture_output=True, text=True
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "host.bench", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "gains" in r.stdout and "monitor" in r.stdout


def test_gains_reports_both_catch_laws_as_docs_protocol_states_them(capsys):
    """docs/protocol.md "Catch": kc = the LQR's (k_xdot, k_theta, k_thetadot); kw = K x (-0.67, 0.568, 4.89, 0.893)."""
    rc, out, _ = run(capsys, "gains")
    assert rc == 0
    K = [
        float(v) for v in out.split("K (x, xdot, theta, thetadot), u = -K x:")[1].split("[")[1].split("]")[0].split(",")
    ]
    wide = [float(v) for v in out.split("the wide catch: u = -kw x, kw = [")[1].split("]")[0].split(",")]
    small = [
        float(v) for v in out.split("the catch: u = -kc (xdot, theta, thetadot), kc = [")[1].split("]")[0].split(",")
    ]
    assert wide == pytest.approx([k * f for k, f in zip(K, (-0.67, 0.568, 4.89, 0.893))], rel=1e-4)
    assert small == pytest.approx(K[1:], rel=1e-4)
    assert "off (catch_wide_theta 1 rad), the wide catch" in out and "from 0.02 rad, the catch" in out
    assert "its threshold would be 0.035 rad" in out


def test_human_output_mentions_saturation_and_poles(capsys):
    rc, out, _ = run(capsys, "gains")
    assert rc == 0
    assert "closed-loop poles" in out and "saturation check" in out and "zeta" in out


def test_models_lists_plants_and_lagrangians(capsys):
    rc, out, _ = run(capsys, "models", "--json")
    rows = {r["name"]: r for r in json.loads(out)["models"]}
    assert rc == 0 and {"seed000", "seed001", "seed002", "seed001_lagrangian", "damped_pendulum"} <= set(rows)
    assert rows["seed001"]["kind"] == "linear" and rows["seed001_lagrangian"]["kind"] == "lagrangian"
    assert "derive" in rows["seed001_lagrangian"]["used_by"] and "derive" not in rows["seed001"]["used_by"]
    assert rows["seed002"]["aliases"] == ["rig"]  # --model rig, which the model errors name, is listed too
    _, text, _ = run(capsys, "models")
    assert text.startswith("seed000") and "seed002 = rig " in text


def test_u_max_above_the_actuators_full_scale_is_refused(capsys, tmp_path):
    # seed002's actuator delivers 30 N at full scale: a 40 N design would be flashed as 30 N without a word
    rc, out, err = run(capsys, "gains", "--u-max", "40", "--out", str(tmp_path / "u40.toml"))
    assert rc == 2 and "full scale 30" in err and not (tmp_path / "u40.toml").exists()

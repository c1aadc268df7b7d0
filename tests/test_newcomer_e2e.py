"""Issue #10, item 3, with real processes: the demo from any directory (3a, 3g), output into a closed pipe
(3c), two programs on one port (3d), and every `pendulum ...` command of docs/usage.md (which holds the
README's) run as written (3b).
Slow (real-time simulated boards, subprocesses), except the demo's start-up timeout."""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from host.files import logfile
from waiting import Output, ctrl_c_works

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
PENDULUM = str(BIN / "pendulum")
ENV = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", PYTHONUNBUFFERED="1")


def pendulum(*args, cwd=None, timeout=120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PENDULUM, *map(str, args)], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout, **kw
    )


def start_sim(link: Path, *extra) -> subprocess.Popen:
    proc = subprocess.Popen(
        [PENDULUM, "sim", "--link", str(link), *map(str, extra)],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not link.exists():
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "pendulum sim did not come up"
        time.sleep(0.05)
    return proc


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)  # the board's Ctrl-C (SIGINT may be ignored in a background job)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def start_log(link: Path, csv_path: Path, duration: int, rows: int, **popen) -> subprocess.Popen:
    """`pendulum log` in the background, returned once its CSV holds `rows` lines (it has the port and records)."""
    log = subprocess.Popen(
        [PENDULUM, "log", "--port", str(link), "--duration", str(duration), "--out", str(csv_path)],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **popen,
    )
    deadline = time.monotonic() + 30
    while not (csv_path.exists() and csv_path.read_text().count("\n") >= rows):
        assert log.poll() is None and time.monotonic() < deadline, log.stderr.read()
        time.sleep(0.05)
    return log


def processes_mentioning(text: str) -> list[int]:
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                if text in (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    found.append(int(d.name))
            except OSError:
                pass
    return found


# ---- 3a: a board that does not start is one line within the timeout, and is not left behind ------------------
# Real time: the demo's start-up timeout (wall clock) is what is tested; no board runs.
def test_demo_start_up_timeout_is_one_line_and_kills_the_board(tmp_path, monkeypatch):
    from host.cli import demo
    from host.errors import BoardError

    fake = tmp_path / "fakepython"
    pidfile = tmp_path / "pid"
    fake.write_text(f"#!/bin/sh\necho $$ > {pidfile}\necho 'compiling the core...'\nexec sleep 60\n")
    fake.chmod(0o755)
    monkeypatch.setattr(demo.sys, "executable", str(fake))
    with pytest.raises(BoardError) as e:
        demo._start_sim("seed002", tmp_path / "board.pty", tmp_path / "board.eeprom", 0.03, "none", timeout=1.0)
    msg = str(e.value)
    assert "\n" not in msg and "did not start" in msg and "compiling the core" in msg
    pid = int(pidfile.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


# ---- 3a, 3g: the demo from another directory with a relative --out-dir; the push only when it happened ---------
# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
@pytest.mark.slow
@pytest.mark.parametrize("push, inside", [("4:5:0.1", True), ("60:5:0.1", False)])
def test_demo_from_any_directory(tmp_path, push, inside):
    r = pendulum("demo", "--out-dir", "out", "--duration", 6, "--push", push, cwd=tmp_path, timeout=180)
    assert r.returncode in (0, 1), r.stderr
    assert "Traceback" not in r.stderr
    out = tmp_path / "out"
    for name in ("gains.toml", "run.csv", "run.png"):
        assert (out / name).is_file(), name
    assert not os.path.lexists(out / "board.pty")  # the board removed its link on exit
    assert processes_mentioning(str(out / "board.pty")) == []  # and is gone
    summary = r.stdout.split("Summary:")[1]
    _, _, cols = logfile.read(out / "run.csv")
    at_tick = float(push.split(":")[0]) / 0.01
    assert (cols["tick"][0] <= at_tick <= cols["tick"][-1]) == inside  # the truth, from the log
    assert ("through a 5 N push" in summary) == inside
    assert ("outside the log" in summary) == (not inside)


# ---- 3c: output into a closed pipe ends quietly --------------------------------------------------------------
def pipe_to_head(*args) -> tuple[int, str, str]:
    p1 = subprocess.Popen([PENDULUM, *map(str, args)], env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p2 = subprocess.Popen(["head", "-1"], stdin=p1.stdout, stdout=subprocess.PIPE)
    p1.stdout.close()
    first = p2.communicate(timeout=60)[0].decode()
    err = p1.stderr.read().decode()
    p1.wait(timeout=60)
    return p1.returncode, first, err


# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
@pytest.mark.slow
def test_closed_pipe_ends_quietly(tmp_path):
    rc, first, err = pipe_to_head("gains")
    assert rc == 0 and first.startswith("model") and err == ""
    rc, first, err = pipe_to_head("gains", "--json")
    assert rc == 0 and first.startswith("{") and err == ""
    link = tmp_path / "board"
    sim = start_sim(link)
    try:
        rc, first, err = pipe_to_head("status", "--port", link)
        assert rc == 0 and first.startswith("board on") and err == ""
        rc, first, err = pipe_to_head("monitor", "--json", "--port", link, "--decimation", 1)
        assert rc == 0 and first.startswith("{") and err == ""
        rc, first, err = pipe_to_head("monitor", "--port", link, "--decimation", 1)
        assert rc == 0 and "theta" in first and "\r" not in first and err == ""
    finally:
        stop(sim)


# ---- 3d: a second program on the port gets "port busy", the log stays clean ---------------------------------
# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
@pytest.mark.slow
def test_status_during_a_log_is_refused_and_the_log_is_clean(tmp_path):
    link = tmp_path / "board"
    sim = start_sim(link)
    try:
        csv_path = tmp_path / "run.csv"
        # 20 s of board time: the two refused `status` runs (about 0.5 s each) must come while it records
        log = start_log(link, csv_path, 20, rows=1)
        busy = [pendulum("status", "--port", link) for _ in range(2)]
        assert log.poll() is None, "the log ended before the test was done"
        out, err = log.communicate(timeout=60)
    finally:
        stop(sim)
    for r in busy:
        assert r.returncode == 2 and "port busy" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert log.returncode == 0, err
    meta, _, cols = logfile.read(tmp_path / "run.csv")
    assert meta["end_dropped"] == 0 and meta["end_corrupted"] == 0 and meta["end_complete"] == "True"


# ---- 3b: every command of the walk-through (docs/usage.md) runs as written; the README's are among them ------
def doc_commands(doc: str) -> list[str]:
    text = (ROOT / doc).read_text()
    lines = []
    for block in re.findall(r"```(?:sh|bash|console)\n(.*?)```", text, re.S):
        lines += [ln.strip() for ln in block.splitlines() if ln.strip().startswith("pendulum ")]
    return lines


def walkthrough_commands() -> list[str]:
    return doc_commands("docs/usage.md")


def _words(line: str) -> list[str]:
    return shlex.split(line, comments=True)


def test_walkthrough_has_the_commands_we_think():
    cmds = walkthrough_commands()
    assert any(c.startswith("pendulum sim --link") and c.split("#")[0].strip().endswith("&") for c in cmds)
    assert any("--poles=" in c for c in cmds)
    for c in cmds:
        _words(c)  # every line is valid shell words


def test_every_readme_command_is_in_the_walkthrough():
    """The README's quick start is run by the walk-through's test: each of its commands, words as written, is a
    command of docs/usage.md."""
    walk = [_words(c) for c in walkthrough_commands()]
    readme = doc_commands("README.md")
    assert len(readme) >= 8
    missing = [c for c in readme if _words(c) not in walk]
    assert not missing, f"README commands not in docs/usage.md (so not run by the walk-through test): {missing}"


# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
@pytest.mark.slow
def test_every_walkthrough_command_runs_as_written(tmp_path):
    """docs/usage.md's port /tmp/pendulum becomes this test's own link (other runs may use /tmp/pendulum); the
    files (rig.toml, run.csv, ...) are written in a scratch directory. `&` starts a background board as the
    shell would; `monitor` and `run` without --duration run until Ctrl-C, which the test sends once the
    command's live view has printed its first line.
    A command on a /dev/tty* port needs the rig and is not run here."""
    link = str(tmp_path / "pendulum")
    work = tmp_path / "work"
    work.mkdir()
    env = dict(ENV, PENDULUM_RUN_DIR=os.environ["PENDULUM_RUN_DIR"])  # this test's own servers only
    background: list[subprocess.Popen] = []
    ran = []
    try:
        for line in walkthrough_commands():
            words = [w.replace("/tmp/pendulum", link) for w in shlex.split(line, comments=True)]
            if words[-1] == "&" and words[1] == "serve":  # the port owner: later commands go through it
                srv = subprocess.Popen(
                    [PENDULUM, *words[1:-1]],
                    cwd=work,
                    env=env,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                )
                first = srv.stdout.readline() if srv.stdout else ""
                assert "owning" in first, (line, first, srv.stderr.read() if srv.poll() is not None else "")
                background.append(srv)
                ran.append(line)
                continue
            if words[-1] == "&":
                assert words[1] == "sim"
                background.append(start_sim(Path(words[3]), *words[4:-1]) if words[2] == "--link" else None)
                ran.append(line)
                continue
            if any(w.startswith("/dev/tty") for w in words):  # needs the rig itself (e.g. upload)
                ran.append(line)
                continue
            argv = [PENDULUM, *words[1:]]
            if words[1] in ("monitor", "run") and "--duration" not in words:  # until Ctrl-C
                p = subprocess.Popen(
                    argv,
                    cwd=work,
                    env=env,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                    preexec_fn=ctrl_c_works,
                )
                output = Output(p)
                try:  # its live view has begun: it has the port and frames come
                    output.wait_for_line(str.strip, f"the first live-view line of `{line}`")
                except AssertionError:
                    p.kill()
                    raise
                p.send_signal(signal.SIGINT)
                out, err = output.communicate(timeout=30)
                assert p.returncode == 0 and "frames" in out and "Traceback" not in err, (line, err)
            else:
                r = subprocess.run(argv, cwd=work, env=env, capture_output=True, text=True, timeout=180)
                ok = (0, 1) if words[1] == "log" else (0,)  # log: 1 = written, with gaps
                assert r.returncode in ok, (line, r.stdout[-500:], r.stderr)
            ran.append(line)
    finally:
        for p in background:
            if p is not None:
                stop(p)
    assert len(ran) == len(walkthrough_commands()) >= 15
    assert (work / "rig.toml").exists() and (work / "run.csv").exists() and (work / "run.png").exists()


# ---- 3f: Ctrl-C during a log keeps the file, marked incomplete ------------------------------------------------
# Real time: `pendulum sim` in its own process, as a user runs it, with the commands on its pty.
@pytest.mark.slow
def test_ctrl_c_during_a_log_keeps_it_marked_incomplete(tmp_path):
    link = tmp_path / "board"
    sim = start_sim(link)
    try:
        csv_path = tmp_path / "run.csv"
        log = start_log(link, csv_path, 30, rows=121, preexec_fn=ctrl_c_works)  # header + some rows
        log.send_signal(signal.SIGINT)
        out, err = log.communicate(timeout=30)
    finally:
        stop(sim)
    assert log.returncode == 130 and "Traceback" not in err
    assert "cut short" in err and "kept" in err and str(csv_path) in err and len(err.strip().splitlines()) == 1
    meta, _, cols = logfile.read(csv_path)
    assert meta["end_complete"] == "False" and meta["end_frames"] == len(cols["t_s"]) > 0
    assert 0 < meta["end_board_seconds"] < 30 and float(meta["planned_duration_s"]) == 30

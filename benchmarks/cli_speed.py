"""How quick the quick commands feel: `pendulum gains` and `pendulum models` against `pendulum --help`.

    python -m benchmarks.cli_speed [--runs N]

Each command runs N times as a fresh process (after one warm-up run, which also fills the derivation cache
in ~/.cache/pendulum); the figure is the median wall time and its ratio to `--help` measured in the same
run.  Targets (issue: quick commands feel instant): gains <= 2.5x, models <= 1.5x.  Prints figures, asserts
nothing: a loaded machine shifts all three alike, so the ratios are the figure to quote.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

COMMANDS = {"--help": ["--help"], "gains": ["gains"], "models": ["models"]}
TARGETS = {"gains": 2.5, "models": 1.5}


def wall_time(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "host", *args], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=7, help="runs per command (default 7)")
    a = ap.parse_args(argv)
    for args in COMMANDS.values():
        wall_time(args)
    med = {}
    for name, args in COMMANDS.items():
        times = [wall_time(args) for _ in range(a.runs)]
        med[name] = statistics.median(times)
    base = med["--help"]
    print(f"{'command':10} {'median [s]':>10} {'x --help':>9} {'target':>7}")
    for name, t in med.items():
        target = f"<= {TARGETS[name]:g}" if name in TARGETS else ""
        print(f"{'pendulum ' + name:16} {t:10.3f} {t / base:9.2f} {target:>7}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

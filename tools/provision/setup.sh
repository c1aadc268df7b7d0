#!/usr/bin/env bash
# tools/provision/setup.sh -- idempotent machine + repo set-up (see README.md here).
#
# Installs, only when missing or out of date:
#   1. Debian packages (GoogleTest, AVR toolchain, simavr, ...)       -> apt-get
#   2. a Python venv at <repo>/.venv with PlatformIO (+ the repo's
#      own Python package, editable, when pyproject.toml exists)     -> pip (PyPI)
#   3. PlatformIO's core package "tool-scons", built from PyPI scons,
#      and this repo's minimal "native" platform                     -> PlatformIO home
#   4. the firmware core as a shared library for the simulated board -> build/sim/
#
# PlatformIO home: $PLATFORMIO_CORE_DIR if set, else ~/.platformio (pio's default), so
# that a plain `pio test -e native` in firmware/ works afterwards, too.
#
# Quiet on success; on failure prints the log of the failing step and exits non-zero.
# Environment knobs: PROVISION_SKIP_APT=1 (never call apt-get), PROVISION_VERBOSE=1.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="$REPO/.venv"
PY="$VENV/bin/python"
PIO="$VENV/bin/pio"
PIO_VERSION="${PROVISION_PIO_VERSION:-6.2.0}"
CORE_DIR="${PLATFORMIO_CORE_DIR:-$HOME/.platformio}"
NATIVE_SRC="$HERE/platform-native"

APT_PACKAGES=(
  g++ make
  libgtest-dev                       # GoogleTest 1.12 for `pio test -e native`
  gcc-avr avr-libc arduino-core-avr  # AVR cross build without the PlatformIO registry
  simavr libsimavr-dev libelf-dev    # simulated board
  avrdude                            # upload to the Mega's stk500v2 bootloader (make flash)
  clang                              # the core's fuzz target (make fuzz, tests/test_fuzz.py) ...
  libclang-rt-14-dev                 # ... and libFuzzer's and the sanitizers' runtimes it links
  llvm                               # llvm-profdata, llvm-cov: make fuzz-coverage
  clang-format                       # make format-check (.clang-format) of firmware/src and firmware/test
  chromium                           # the dashboard's browser test (tests/test_dashboard.py, via playwright)
)

# PlatformIO must not wait on its (unreachable) registry for update checks / telemetry.
export PLATFORMIO_SETTING_ENABLE_TELEMETRY=no
export PLATFORMIO_SETTING_CHECK_PLATFORMIO_INTERVAL=3650
export PIP_DISABLE_PIP_VERSION_CHECK=1

LOG="$(mktemp -t provision.XXXXXX.log)"
WORK="$(mktemp -d -t provision.XXXXXX)"
trap 'rm -rf "$WORK" "$LOG"' EXIT

say() { [ "${PROVISION_VERBOSE:-0}" = 1 ] && echo "provision: $*" >&2 || true; }

# run DESCRIPTION CMD... : run quietly, show the log only on failure
run() {
  local what="$1"; shift
  say "$what"
  if ! "$@" >"$LOG" 2>&1; then
    echo "provision: FAILED: $what" >&2
    echo "provision: command: $*" >&2
    cat "$LOG" >&2
    exit 1
  fi
}

# ---------------------------------------------------------------- 1. Debian packages
apt_step() {
  local missing=() p
  for p in "${APT_PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
      missing+=("$p")
    fi
  done
  # venv needs ensurepip; Debian's system python3 only has it with python3-venv
  if ! python3 -c 'import venv, ensurepip' >/dev/null 2>&1; then
    missing+=(python3-venv)
  fi
  [ ${#missing[@]} -eq 0 ] && return 0
  if [ "${PROVISION_SKIP_APT:-0}" = 1 ]; then
    echo "provision: missing Debian packages (PROVISION_SKIP_APT=1): ${missing[*]}" >&2
    exit 1
  fi
  local sudo=()
  if [ "$(id -u)" != 0 ]; then sudo=(sudo); fi
  run "apt-get update" "${sudo[@]}" apt-get update -q
  run "apt-get install ${missing[*]}" env DEBIAN_FRONTEND=noninteractive \
    "${sudo[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
}

# ---------------------------------------------------------------- 2. venv + PlatformIO
venv_step() {
  if [ ! -x "$PY" ]; then
    run "create venv $VENV" python3 -m venv "$VENV"
  fi
  if ! "$PY" -c "import platformio, sys; sys.exit(platformio.__version__ != '$PIO_VERSION')" \
      >/dev/null 2>&1; then
    run "pip install platformio==$PIO_VERSION" "$PY" -m pip install -q "platformio==$PIO_VERSION"
  fi
  # The repo's own Python package (host/), when it exists; re-install when pyproject changes, or the
  # version it takes from firmware/src/core.h (CORE_FW_VERSION_*: the installed metadata must follow it).
  if [ -f "$REPO/pyproject.toml" ]; then
    local stamp="$VENV/.provision-pyproject.sha256" want have=""
    want="$({ cat "$REPO/pyproject.toml"; grep -s '^#define CORE_FW_VERSION_' "$REPO/firmware/src/core.h" || true; } \
      | sha256sum | cut -d' ' -f1)"
    [ -f "$stamp" ] && have="$(cat "$stamp")"
    if [ "$want" != "$have" ]; then
      local extras
      extras="$("$PY" - "$REPO/pyproject.toml" <<'EOF'
import sys, tomllib
with open(sys.argv[1], "rb") as f:
    opt = tomllib.load(f).get("project", {}).get("optional-dependencies", {})
print(",".join(e for e in ("test", "dev") if e in opt))
EOF
)"
      run "pip install -e $REPO${extras:+[$extras]}" \
        "$PY" -m pip install -q -e "$REPO${extras:+[$extras]}"
      echo "$want" >"$stamp"
    fi
  fi
  # pytest for `make test`, if the package did not bring it
  if [ -d "$REPO/tests" ] && ! "$PY" -c 'import pytest' >/dev/null 2>&1; then
    run "pip install pytest" "$PY" -m pip install -q pytest
  fi
}

# ---------------------------------------------------------------- 3. PlatformIO packages
piopm_owner() {  # piopm_owner PKGDIR -> owner recorded in PKGDIR/.piopm (or nothing)
  "$PY" - "$1/.piopm" <<'EOF' 2>/dev/null || true
import json, sys
print((json.load(open(sys.argv[1])).get("spec") or {}).get("owner") or "")
EOF
}

set_piopm_owner() {  # pio finds core packages only under owner "platformio"
  "$PY" - "$1/.piopm" <<'EOF'
import json, sys
path = sys.argv[1]
with open(path) as f:
    meta = json.load(f)
meta.setdefault("spec", {})["owner"] = "platformio"
with open(path, "w") as f:
    json.dump(meta, f)
EOF
}

tool_scons_step() {
  # The version pio wants, e.g. "~4.41101.0" -> package 4.41101.0 -> PyPI scons 4.11.1
  local req pkgver sconsver dir="$CORE_DIR/packages/tool-scons"
  req="$("$PY" -c 'from platformio.dependencies import get_core_dependencies as d; print(d()["tool-scons"])')"
  pkgver="${req#\~}"; pkgver="${pkgver#^}"
  sconsver="$("$PY" -c "n=int('$pkgver'.split('.')[1]); print(f'{n//10000}.{n//100%100}.{n%100}')")"
  if [ -f "$dir/scons.py" ] && [ -f "$dir/SCons/__init__.py" ] \
     && [ "$(piopm_owner "$dir")" = platformio ] \
     && grep -q "\"version\": \"$pkgver\"" "$dir/package.json" 2>/dev/null; then
    return 0
  fi
  local pkg="$WORK/tool-scons"
  run "pip download scons==$sconsver into a tool-scons package" \
    "$PY" -m pip install -q --no-deps --no-compile --target "$pkg" "scons==$sconsver"
  rm -rf "$pkg/bin"
  cat >"$pkg/scons.py" <<'EOF'
#!/usr/bin/env python3
# Entry point PlatformIO runs as `python scons.py ...` (built by tools/provision/setup.sh).
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import SCons.Script  # noqa: E402

if __name__ == "__main__":
    SCons.Script.main()
EOF
  cat >"$pkg/package.json" <<EOF
{
  "name": "tool-scons",
  "version": "$pkgver",
  "description": "SCons software construction tool $sconsver (from PyPI, packaged locally by tools/provision/setup.sh)",
  "keywords": ["build tool"],
  "homepage": "https://scons.org",
  "license": "MIT",
  "system": "*"
}
EOF
  if [ -d "$dir" ]; then
    run "remove old tool-scons" rm -rf "$dir"
  fi
  run "pio pkg install tool-scons" "$PIO" pkg install -g -t "file://$pkg"
  [ -f "$dir/.piopm" ] || { echo "provision: tool-scons not found in $dir after install" >&2; exit 1; }
  run "set tool-scons owner" set_piopm_owner "$dir"
}

native_platform_step() {
  local dir="$CORE_DIR/platforms/native"
  # An official platformio/native (a user with internet) is just as good: leave it alone.
  if [ -f "$dir/platform.json" ] && [ "$(piopm_owner "$dir")" = platformio ]; then
    return 0
  fi
  if [ -f "$dir/platform.json" ] \
     && cmp -s "$dir/platform.json" "$NATIVE_SRC/platform.json" \
     && cmp -s "$dir/builder/main.py" "$NATIVE_SRC/builder/main.py"; then
    return 0
  fi
  if [ -d "$dir" ]; then
    run "remove old native platform" rm -rf "$dir"
  fi
  # install from a clean copy, so no stray build/cache files end up in the package
  local pkg="$WORK/platform-native"
  cp -r "$NATIVE_SRC" "$pkg"
  find "$pkg" -name __pycache__ -prune -exec rm -rf {} +
  run "pio pkg install native platform" "$PIO" pkg install -g -p "file://$pkg"
  [ -f "$dir/platform.json" ] || { echo "provision: native platform not found in $dir after install" >&2; exit 1; }
}

# ---------------------------------------------------------------- 4. the simulated board's core
# The firmware core compiled natively for host/sim_plant.py (g++, no PlatformIO); a no-op when
# build/sim/libpendulum_core.so is newer than every firmware source.
sim_core_step() {
  [ -f "$REPO/host/firmware/corelib.py" ] || return 0
  run "build the firmware core for the simulated board" "$PY" -m host.firmware.corelib
}

apt_step
venv_step
tool_scons_step
native_platform_step
sim_core_step
say "done"

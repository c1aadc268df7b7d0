# Top-level entry points. Every target provisions first (tools/provision/setup.sh,
# idempotent and quiet; fast when everything is already there).
#
#   make demo    the main job: pendulum demo (design, simulated board, flash, arm, log, plot)
#   make test    every test: firmware unit tests (pio test -e native), then Python tests
#   make test-fast   the firmware unit tests and the fast Python tests (pytest -m "not slow")
#   make test-firmware / make test-python   either half alone
#   make setup   only the provisioning
#   make lint    ruff (lint, format) and mypy of the Python, clang-format of the C++ (make test runs it first)
#   make format  rewrite the sources in that style
#   make flash PORT=/dev/ttyACM0   build the AVR image and upload it with avrdude (pendulum upload)
#   make fuzz    a libFuzzer campaign on the firmware core (FUZZ_SECONDS=600, FUZZ_JOBS=1; docs/fuzzing.md)
#   make fuzz-coverage   llvm-cov of the core over the fuzz corpora: what the fuzzer does not reach

SHELL := /bin/bash
.DEFAULT_GOAL := test

VENV   := $(CURDIR)/.venv
PIO    := $(VENV)/bin/pio
PYTHON := $(VENV)/bin/python

# Python's byte-code cache on, kept out of the source tree in build/pycache: an environment that sets
# PYTHONDONTWRITEBYTECODE (this CI's does) otherwise recompiles every module in every test process and every
# `pendulum` the tests start (pytest's collection alone: 7.5 s -> 3.4 s per worker on this machine).
unexport PYTHONDONTWRITEBYTECODE
export PYTHONPYCACHEPREFIX := $(CURDIR)/build/pycache

# PlatformIO must not wait on its registry for update checks or telemetry.
export PLATFORMIO_SETTING_ENABLE_TELEMETRY := no
export PLATFORMIO_SETTING_CHECK_PLATFORMIO_INTERVAL := 3650

# The main job: the whole bench story on the simulated board (host/cli/demo.py).
DEMO_CMD = $(VENV)/bin/pendulum demo

.PHONY: setup lint format format-check test test-fast test-firmware test-python test-python-fast demo flash fuzz clean

setup:
	@bash tools/provision/setup.sh

# The lint: ruff (lint and format) and mypy of the Python (both pinned in the dev extra; settings in
# pyproject.toml's [tool.ruff] and [tool.mypy], whose `files` say which packages mypy checks), and clang-format
# of the firmware's C++ (Debian's clang-format 14; settings in .clang-format).
LINT_PATHS = host benchmarks tests tools firmware/fuzz
FORMAT_FILES = $(wildcard firmware/src/*.cpp firmware/src/*.h firmware/src/hal/*.cpp firmware/src/hal/*.h \
                          firmware/test/test_core/*.cpp firmware/test/test_core/*.h)

lint: setup
	$(VENV)/bin/ruff check $(LINT_PATHS)
	$(VENV)/bin/ruff format --check $(LINT_PATHS)
	@echo "clang-format --dry-run -Werror (firmware/src, firmware/test: $(words $(FORMAT_FILES)) files)"
	@clang-format --dry-run -Werror $(FORMAT_FILES)
	$(VENV)/bin/mypy

# Rewrites the sources in the house style (what `make lint` checks).
format: setup
	$(VENV)/bin/ruff format $(LINT_PATHS)
	clang-format -i $(FORMAT_FILES)

format-check: setup
	$(VENV)/bin/ruff format --check $(LINT_PATHS)
	clang-format --dry-run -Werror $(FORMAT_FILES)

# test-python does not depend on test-firmware: `make test-python` runs the Python tests alone
# (a plain `make test` still runs the lint and the firmware's first, in the order listed).
test: lint test-firmware test-python

test-fast: test-firmware test-python-fast

test-firmware: setup
	cd firmware && $(PIO) test -e native

# pytest exits 5 when it collects nothing: that is not a failure here.
# pytest-xdist (the test extra): one worker more than the cores, because a fifth of the suite waits in real time
# (the README walk-through's board, pty sessions, simavr) and a third worker fills that wait (on this 2-core
# machine, cold reach cache: pytest 6:44 with 2 workers, 5:34 with 3 when this was chosen; a fourth worker only
# adds contention, 4:23 against 4:15 later; now `make test` takes 3:51 in all, the fast set 41 s); work stealing
# so that the long tests (ordered first by tests/conftest.py) do not leave a core idle at the end. PYTEST_JOBS=auto is one per core,
# PYTEST_JOBS=0 runs serially.
PYTEST_JOBS ?= $(shell echo $$(( $$(nproc 2>/dev/null || echo 1) + 1 )))
PYTEST_XDIST = $(if $(filter 0,$(PYTEST_JOBS)),,-n $(PYTEST_JOBS) --dist worksteal)
PYTEST_RUN = if [ -n "$$(find tests -name 'test_*.py' -o -name '*_test.py' 2>/dev/null | head -1)" ]; then \
	  echo "$(PYTHON) -m pytest -q $(PYTEST_XDIST) tests $(1)"; \
	  rc=0; $(PYTHON) -m pytest -q $(PYTEST_XDIST) tests $(1) || rc=$$?; \
	  if [ $$rc -eq 5 ]; then rc=0; fi; exit $$rc; \
	fi

test-python: setup
	@$(call PYTEST_RUN,)

test-python-fast: setup
	@$(call PYTEST_RUN,-m 'not slow')

demo: setup
	$(DEMO_CMD)

# Build with Debian's avr-gcc (tools/avr/build.py) and upload through the Mega's stk500v2 bootloader
# with avrdude; refused while the board is ARMED or RUNNING (host/procedures/upload.py, docs/avr.md).
ifneq ($(filter flash,$(MAKECMDGOALS)),)
ifeq ($(strip $(PORT)),)
$(error make flash needs the board's serial port: make flash PORT=/dev/ttyACM0)
endif
endif
flash: setup
	$(VENV)/bin/pendulum upload --port "$(PORT)"

# Long fuzz campaign on the firmware core (firmware/fuzz/); new inputs go to build/fuzz/corpus,
# reproducers to build/fuzz/artifacts. The short fixed run is tests/test_fuzz.py.
FUZZ_SECONDS ?= 600
FUZZ_JOBS    ?= 1
fuzz: setup
	$(PYTHON) firmware/fuzz/fuzz.py run --seconds $(FUZZ_SECONDS) --jobs $(FUZZ_JOBS)

# Source coverage of the core (llvm-cov) over the committed corpus and the campaign's and CI run's
# corpora: build/fuzz/coverage/summary.txt, functions.txt (per function), show.txt (unreached code).
fuzz-coverage: setup
	$(PYTHON) firmware/fuzz/fuzz.py coverage

clean:
	rm -rf firmware/.pio

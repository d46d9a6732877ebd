# make test: virtual environment + project with test dependencies + the whole test suite.
# make test-fast: the same environment, the unit tier only (in memory, seconds).
# make demo: virtual environment + project + both daemons over loopback UDP on the paper scenario -> out/demo/.
# make study: the delay study (0 and 500 ms each way) -> out/study/report.md.
# make compare: the schemes (paper, tdpa, wave) at 0-1000 ms with jitter and loss, on paper.yaml and wall.yaml -> out/compare/compare.md.
# make compose: the delay experiment in two containers (DELAY_MS, default 500) -> out/compose/, exit codes checked.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: all test test-fast test-thorough test-bench lint demo study compare compose bench clean web chromium

# the browser master's page: three.js from the npm registry at the version web/package-lock.json
# pins (npm ci checks its integrity hash), copied into the package's static directory; no CDN
# at run time.  Without npm the page's 3D view is missing and the master's log says so.
WEB_VENDOR := common/runtime/web/vendor
$(WEB_VENDOR)/three.module.js: web/package.json web/package-lock.json
	@if command -v npm >/dev/null 2>&1; then \
	  npm ci --prefix web --no-audit --no-fund --silent && mkdir -p $(WEB_VENDOR) && \
	  cp web/node_modules/three/build/three.module.js web/node_modules/three/build/three.core.js \
	     web/node_modules/three/LICENSE $(WEB_VENDOR)/; \
	else echo "make: npm not found: the browser page's three.js is not vendored (apt-get install npm)"; fi
web: $(WEB_VENDOR)/three.module.js

# the browser tests' Chromium (Debian's; Playwright drives it, downloads none)
chromium:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	  { command -v apt-get >/dev/null 2>&1 && (apt-get update -q && apt-get install -y -q chromium) || \
	    echo "make: no chromium and no apt-get: the browser tests will skip"; }

# `make` alone: the build (the environment first if needed) and the browser page's three.js,
# so that no later target (test-fast, demo) pays for npm
.DEFAULT_GOAL := all
all: $(STAMP) web
ENV := $(VENV)/.environment
# where a C compiler exists every extension must build (setup.py then stops at one that does
# not, rather than leave its previous library in place)
REQUIRE := $(if $(shell command -v "$${CC:-cc}" 2>/dev/null),TELEOP_REQUIRE_EXTENSIONS=1)
JOBS ?= $(shell nproc 2>/dev/null || echo 2)

# The environment: a venv, the project's dependencies, the project itself editable, and the
# build requirements (setuptools, mypy for mypyc) installed in it, so that the build below runs
# in place in this environment rather than in a new isolated one each time.  Remade only when
# pyproject.toml changes.  TELEOP_NO_EXTENSIONS: pip's editable install builds in a temporary
# directory, which the in-place build could not reuse; the extensions are left to it.
$(ENV): pyproject.toml
	@echo "make: creating the environment in $(VENV): pip, the build requirements, the project's dependencies"
	@echo "      with its test and sweep extras (about 2 minutes the first time; again only when pyproject.toml changes)"
	$(PYTHON) -m venv $(VENV)
	@# the metadata an older install wrote into the tree (pip install -e with build isolation):
	@# from the repository's root it would shadow the venv's, entry points and all
	rm -rf omni_teleop.egg-info
	@echo "make: [1/4] upgrading pip (some 10 s)"
	$(PY) -m pip install --quiet --upgrade pip
	@echo "make: [2/4] the build requirements and the dependencies (pip, quietly)"
	$(PY) -m pip install --quiet --upgrade 'setuptools>=77' 'mypy>=1.10,<3'
	TELEOP_NO_EXTENSIONS=1 $(PY) -m pip install --quiet --no-build-isolation -e '.[test,sweep]'
	touch $(ENV)

# the modules mypyc compiles (common.model.compiled.MODULES, and their neighbours) and the C
# kernels: an edit rebuilds in place what it changed, and nothing else.  mypyc compiles the
# group to one shared library, one C file per module, and rewrites a generated C file only
# where its text changed; setup.py's build_ext compiles only the C files newer than their
# objects, on every core, and links the library again (a one-line edit of one module: some
# 15 s here, docs/performance.md).  Until then an edited module runs from its source, with a
# warning.
COMPILED_SOURCES := $(wildcard common/core/*.py common/hal/sim/*.py) common/model/dynamics.py common/model/rows.py common/hal/device.py common/model/compiled.py
C_SOURCES := common/model/_plant.c common/model/_wire.c common/model/_tracefmt.c common/model/omni.h common/hal/_hdservo.c

$(STAMP): $(ENV) setup.py $(C_SOURCES) $(COMPILED_SOURCES)
	@echo "make: [3/4] the C kernels and the control loop's modules compiled in place (mypyc; some 2 minutes the"
	@echo "      first time on a 2-core machine, seconds after an edit of one module)"
	$(REQUIRE) $(PY) setup.py --quiet build_ext --inplace --parallel $(JOBS)
	@echo "make: [4/4] writing the bytecode, checking that everything compiled"
	@# the project's bytecode written once: where PYTHONDONTWRITEBYTECODE is set (as on this
	@# project's machines) every command would compile its modules again, some 20 ms a start
	@# (Python still checks each file's time stamp: an edited module is compiled afresh)
	$(PY) -m compileall -q common master slave
	@# the C kernels are optional, but where a compiler exists they must have been built
	@if command -v "$${CC:-cc}" >/dev/null 2>&1; then \
	  $(PY) -c "from common.model import kernels; import sys; s = kernels.status(); print('kernels:', s); sys.exit(0 if set(s.values()) == {'compiled'} or kernels.PURE_PYTHON else 'a C compiler is here but the kernels did not build')" || exit 1; \
	  $(PY) -c "import common.hal._hdservo" || { echo 'a C compiler is here but the OpenHaptics servo callback (common/hal/_hdservo.c) did not build'; exit 1; }; \
	  $(PY) -c "from common.model import compiled, kernels; import sys; print('modules of the loop:', compiled.status()); sys.exit(0 if compiled.STATE['mode'] == 'compiled' or kernels.PURE_PYTHON else 'a C compiler is here but mypyc did not compile the loop modules')" || exit 1; \
	fi
	touch $(STAMP)
	@echo "make: installed in $(VENV)"

# static checks over the whole package, with the configuration in pyproject.toml
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m mypy

# pytest caches the test modules it rewrites (its assertion messages) in tests/__pycache__,
# but only where bytecode may be written: where PYTHONDONTWRITEBYTECODE is set (as on this
# project's machines) every worker rewrote all of them at every run (collection 7.9 s -> 3.9 s
# here), so the test targets run without it
PYTEST := env -u PYTHONDONTWRITEBYTECODE $(PY) -m pytest

# everything but the benchmarks (test-bench), and the static checks; the test files on
# TEST_JOBS workers (pytest-xdist), each file whole on one (its module fixtures once): most
# of the suite is daemons running in real time, which two workers overlap (6.5 min -> 3.5 here)
TEST_JOBS ?= 2
# The static checks run beside the tests (the two workers leave a core idle a third of the
# time: the daemons' tests wait in real time); their output is printed after the tests', and
# either failing fails the target.  TELEOP_PREBUILD_IMAGE: the compose test's container image
# is built from the start, beside the tests (tests/container.py), not when that test comes.
test: $(STAMP) web chromium
	@$(MAKE) --no-print-directory lint > $(VENV)/lint.log 2>&1 & lint=$$!; \
	TELEOP_PREBUILD_IMAGE=1 $(PYTEST) -q -m "not bench" -n $(TEST_JOBS) --dist loadfile; rc=$$?; \
	wait $$lint; lrc=$$?; echo "make test: static checks (make lint):"; cat $(VENV)/lint.log; \
	[ $$lrc -eq 0 ] || echo "make test: the static checks failed"; \
	[ $$rc -eq 0 ] && [ $$lrc -eq 0 ]

test-fast: $(STAMP) web
	$(PYTEST) -q -m unit -n $(TEST_JOBS) --dist loadfile

# the property tests and the slow tests' own draws with many examples (tests/conftest.py's thorough
# profile: hypothesis, and conftest.examples for the tests that draw their own cases); CI runs it
test-thorough: $(STAMP)
	TELEOP_HYPOTHESIS=thorough $(PYTEST) -q -m "unit or draws" -n $(TEST_JOBS)

# the benchmark scripts run briefly (tests/test_bench.py): they work and write their JSON
test-bench: $(STAMP)
	$(PYTEST) -q -m bench

# make demo FOXGLOVE_PORT=8765: both sides live in Foxglove on ws://127.0.0.1:8765 (docs/recording.md)
FOXGLOVE_PORT ?=
demo: $(STAMP) web
	$(VENV)/bin/teleop-experiment --scenario config/scenarios/paper.yaml --mode realtime --out out/demo $(if $(FOXGLOVE_PORT),--foxglove-port $(FOXGLOVE_PORT))

study: $(STAMP)
	$(VENV)/bin/teleop-study --scenario config/scenarios/paper.yaml --mode virtual --out out/study

compare: $(STAMP)
	$(VENV)/bin/teleop-study --schemes paper,tdpa,wave --scenarios config/scenarios/paper.yaml,config/scenarios/wall.yaml \
	  --delays 0,100,250,500,1000 --jitter-ms 5 --loss 0.01 --out out/compare

COMPOSE ?= $(shell docker compose version >/dev/null 2>&1 && echo "docker compose" || echo docker-compose)
DELAY_MS ?= 500

# a real-time budget for each container where the host's dockerd has one to give (cgroup v1,
# dockerd --cpu-rt-runtime): SCHED_FIFO in the containers (docs/performance.md); else none
CPU_RT_RUNTIME ?= $(shell test "$$(cat /sys/fs/cgroup/cpu/docker/cpu.rt_runtime_us 2>/dev/null || echo 0)" -ge 800000 && echo 400ms || echo 0ms)

compose:
	mkdir -p out/compose
	DELAY_MS=$(DELAY_MS) CPU_RT_RUNTIME=$(CPU_RT_RUNTIME) $(COMPOSE) up --build
	@for s in slave master report; do \
	  c=$$($(COMPOSE) ps -a -q $$s 2>/dev/null || $(COMPOSE) ps -q $$s); \
	  code=$$(docker inspect -f '{{.State.ExitCode}}' $$c); \
	  echo "compose: $$s exited $$code"; test "$$code" = 0 || exit 1; \
	done
	@ls out/compose/trace.csv out/compose/summary.json out/compose/joint1.png

bench: $(STAMP)
	$(PY) bench/virtual_speed.py
	$(PY) bench/experiment_speed.py --runs 5
	$(PY) bench/trace_format.py
	$(PY) bench/sweep_throughput.py
	$(PY) bench/estimator_noise.py
	$(PY) bench/timer_floor.py --mode timerfd
	$(PY) bench/timer_floor.py --mode sleep
	$(PY) bench/loop_timing.py --record
	$(PY) bench/loop_timing.py --record --rate 4000
	$(PY) bench/tick_cost.py
	$(PY) bench/browser_tick.py
	$(PY) bench/max_rate.py --rates 1600,3200,4000,5000,6400
	$(PY) bench/memory.py
	$(PY) bench/interruptions.py

clean:
	rm -rf $(VENV) out .pytest_cache build common/model/_compiled.json web/node_modules $(WEB_VENDOR) omni_teleop.egg-info
	find common -name '*.so' -delete

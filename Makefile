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

.PHONY: test test-fast demo study compare compose bench clean web chromium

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

# the modules mypyc compiles (common.model.compiled.MODULES, and their neighbours): an edit
# rebuilds them; until then they run from their source, with a warning
COMPILED_SOURCES := $(wildcard common/core/*.py common/hal/sim/*.py) common/model/dynamics.py common/model/rows.py common/hal/device.py common/model/compiled.py

$(STAMP): pyproject.toml setup.py common/model/_plant.c common/model/_control.c common/model/_wire.c common/model/_tracefmt.c common/model/omni.h common/hal/_hdservo.c $(COMPILED_SOURCES)
	@echo "make: installing into $(VENV): pip, the project with its test and sweep extras, its C kernels and"
	@echo "      the control loop's modules compiled with mypyc. The first time takes some 5 minutes on a"
	@echo "      2-core machine (mypyc compiles for most of it, quietly); later makes skip it until a source changes."
	$(PYTHON) -m venv $(VENV)
	@echo "make: [1/4] upgrading pip (some 10 s)"
	$(PY) -m pip install --quiet --upgrade pip
	@# the optional C extensions built in place before: gone first, so that one that no longer
	@# builds cannot hide behind its old library (the check below then names it)
	rm -f common/model/_plant.*.so common/model/_control.*.so common/model/_wire.*.so common/model/_tracefmt.*.so common/hal/_hdservo.*.so
	@echo "make: [2/4] the dependencies and the project, its C kernels and mypyc modules compiled (some 4 minutes)"
	$(PY) -m pip install --quiet -e '.[test,sweep]'
	@echo "make: [3/4] writing the bytecode"
	@# the project's bytecode written once: where PYTHONDONTWRITEBYTECODE is set (as on this
	@# project's machines) every command would compile its modules again, some 20 ms a start
	@# (Python still checks each file's time stamp: an edited module is compiled afresh)
	$(PY) -m compileall -q common master slave
	@echo "make: [4/4] checking that the compiled parts load"
	@# the C kernels are optional, but where a compiler exists they must have been built
	@if command -v "$${CC:-cc}" >/dev/null 2>&1; then \
	  $(PY) -c "from common.model import kernels; import sys; s = kernels.status(); print('kernels:', s); sys.exit(0 if set(s.values()) == {'compiled'} or kernels.PURE_PYTHON else 'a C compiler is here but the kernels did not build')" || exit 1; \
	  $(PY) -c "import common.hal._hdservo" || { echo 'a C compiler is here but the OpenHaptics servo callback (common/hal/_hdservo.c) did not build'; exit 1; }; \
	  $(PY) -c "from common.model import compiled, kernels; import sys; print('modules of the loop:', compiled.status()); sys.exit(0 if compiled.STATE['mode'] == 'compiled' or kernels.PURE_PYTHON else 'a C compiler is here but mypyc did not compile the loop modules')" || exit 1; \
	fi
	touch $(STAMP)
	@echo "make: installed in $(VENV)"

test: $(STAMP) web chromium
	$(PY) -m pytest -q

test-fast: $(STAMP) web
	$(PY) -m pytest -q -m unit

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
	rm -rf $(VENV) out .pytest_cache build common/model/*.so web/node_modules $(WEB_VENDOR)

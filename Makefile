# make test: virtual environment + project with test dependencies + the whole test suite.
# make demo: virtual environment + project + both daemons over loopback UDP on the paper scenario -> out/demo/.
# make study: the delay study (0 and 500 ms each way) -> out/study/report.md.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: test demo study bench clean

$(STAMP): pyproject.toml setup.py common/model/_plant.c common/model/_control.c common/model/omni.h
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	$(VENV)/bin/teleop-experiment --scenario config/scenarios/paper.yaml --mode realtime --out out/demo

study: $(STAMP)
	$(VENV)/bin/teleop-study --scenario config/scenarios/paper.yaml --mode virtual --out out/study

bench: $(STAMP)
	$(PY) bench/virtual_speed.py
	$(PY) bench/estimator_noise.py
	$(PY) bench/timer_floor.py --mode timerfd
	$(PY) bench/timer_floor.py --mode sleep
	$(PY) bench/loop_timing.py --record
	$(PY) bench/loop_timing.py --record --rate 4000
	$(PY) bench/tick_cost.py
	$(PY) bench/max_rate.py --rates 1600,3200,4000,5000,6400
	$(PY) bench/memory.py
	$(PY) bench/interruptions.py

clean:
	rm -rf $(VENV) out .pytest_cache build common/model/*.so

# The commands of the README: `make demo`, `make test`, `make test-fast`. Each creates (or
# reuses) .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
BENCH_STAMP := $(VENV)/.installed-bench

.PHONY: all demo test test-fast lint pytest bench bags soak graph-faults clean venv

all: test

# The venv, then arm2r itself installed editable into it: every executable in .venv/bin runs from
# any directory, without a ROS install.
$(STAMP): requirements.txt constraints.txt setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt -c constraints.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(PY) -m arm2r.demo

lint: $(STAMP)
	$(VENV)/bin/ruff check .

pytest: $(STAMP)
	$(PY) -m pytest

test: lint pytest

# The tests that need no DDS and start no process (conftest marks the others `dds`), with 25
# seeded examples per property test instead of 100 (ARM2R_TEST_FAST). Two sessions side by
# side, one per core, of about the same CPU time: the sympy derivation and the dynamics, the rest.
FAST_FIRST := test/test_symbolic.py test/test_dynamics.py
FAST := ARM2R_TEST_FAST=1 $(PY) -m pytest -q -m 'not dds'
test-fast: $(STAMP)
	$(FAST) $(FAST_FIRST) & first=$$!; \
	$(FAST) $(addprefix --ignore=,$(FAST_FIRST)); rest=$$?; \
	wait $$first && exit $$rest

$(BENCH_STAMP): $(STAMP) bench/requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check -r bench/requirements.txt
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(PY) bench/run.py

# Every scenario bag, or some: `make bags BAGS="excitation trajectory"`.
BAGS ?=
bags: $(STAMP)
	$(PY) -m arm2r.scenarios --out bags $(BAGS)

soak: $(STAMP)
	$(PY) bench/soak.py

# The longer shared-graph attacks of docs/reliability.md (floods, huge messages, 50 SIGINTs).
graph-faults: $(STAMP)
	$(PY) tools/graph_faults.py

clean:
	rm -rf build install log out .pytest_cache

# Two commands on a fresh machine:  `make demo`  and  `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow lint bench notebooks-strip firmware clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

## demo: set up and run the main job on the bundled defaults (50 s session -> plots in demo-out/)
demo: $(STAMP)
	$(VENV)/bin/p3dof demo --out demo-out

## test: set up, lint, and run the test suite (slow suites excluded)
test: $(STAMP)
	$(VENV)/bin/ruff check p3dof solvers tests benchmarks examples
	$(PY) -m pytest -m "not slow" -q

test-slow: $(STAMP)
	$(PY) -m pytest -m slow -q

lint: $(STAMP)
	$(VENV)/bin/ruff check p3dof solvers tests benchmarks examples
	$(VENV)/bin/ruff format --check p3dof solvers tests benchmarks examples

bench: $(STAMP)
	$(PY) benchmarks/bench_kinematics.py
	$(PY) benchmarks/bench_models.py
	$(PY) -m solvers.benchmark

firmware:
	$(MAKE) -C firmware
	$(MAKE) -C firmware sim

notebooks-strip: $(STAMP)
	$(PY) notebooks/strip_outputs.py

clean:
	rm -rf $(VENV) build *.egg-info

# Two commands on a fresh machine:  `make demo`  and  `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
SRC    := p3dof solvers tests benchmarks examples

PHONY_FAST := test-fast
.PHONY: demo test test-fast test-slow lint typecheck docs notebooks bench notebooks-strip firmware clean \
        ik workspace scene emulate

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

## demo: set up and run the main job on the bundled defaults (50 s session -> plots in demo-out/)
demo: $(STAMP)
	$(VENV)/bin/p3dof demo --out demo-out
	@echo "p3dof is installed in $(VENV): run '. $(VENV)/bin/activate' to put 'p3dof' on your PATH"

## test: set up, lint, type-check, build the docs, and run the test suite (slow suites excluded) on
## every core (pytest-xdist; the tests use their own free ports and temporary folders)
test: $(STAMP)
	$(VENV)/bin/ruff check $(SRC)
	$(VENV)/bin/mypy
	$(VENV)/bin/sphinx-build -E -q -W --keep-going -b html docs docs/_build/html
	$(PY) -m pytest -m "not slow" -q -n auto

## test-fast: the unit tests of the library (no processes, browsers, firmware or live loops;
## tests/conftest.py sorts them): under a minute
test-fast: $(STAMP)
	$(PY) -m pytest -m "not slow and not e2e" -q -n auto

## test-slow: the long suites (fresh-venv install of the wheel with all dependencies, soak runs)
test-slow: $(STAMP)
	$(PY) -m pytest -m slow -q

lint: $(STAMP)
	$(VENV)/bin/ruff check $(SRC)
	$(VENV)/bin/ruff format --check $(SRC)
	$(VENV)/bin/mypy

typecheck: $(STAMP)
	$(VENV)/bin/mypy

## docs: the API reference (autodoc) and the pages in docs/, warnings are errors -> docs/_build/html
docs: $(STAMP)
	$(VENV)/bin/sphinx-build -E -W --keep-going -b html docs docs/_build/html

## notebooks: execute the notebooks to HTML in docs/_build/notebooks (nothing else is written)
notebooks: $(STAMP)
	$(VENV)/bin/jupyter nbconvert --to html --execute --output-dir docs/_build/notebooks notebooks/*.ipynb

bench: $(STAMP)
	$(VENV)/bin/p3dof bench --out bench-out
	$(PY) benchmarks/bench_kinematics.py
	$(PY) benchmarks/bench_models.py
	$(PY) benchmarks/bench_cueing.py
	$(PY) benchmarks/bench_dynamics.py
	$(PY) benchmarks/bench_solvers.py

# common commands without activating the venv
ik: $(STAMP)
	$(VENV)/bin/p3dof ik $(ARGS)
workspace: $(STAMP)
	$(VENV)/bin/p3dof workspace --out ws $(ARGS)
scene: $(STAMP)
	$(VENV)/bin/p3dof scene --out scene-out --screenshot $(ARGS)
emulate: $(STAMP)
	$(VENV)/bin/p3dof emulate $(ARGS)

firmware:
	$(MAKE) -C firmware
	$(MAKE) -C firmware sim

notebooks-strip: $(STAMP)
	$(PY) notebooks/strip_outputs.py

clean:
	rm -rf $(VENV) build dist *.egg-info docs/_build

# Two commands set up and test tangle-gym on a fresh machine:
#   make setup   # virtual env in .venv, CPU torch first, then the package with its dev extra
#   make test    # the whole test suite (slow physics tests included)
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup test test-fast demo bench
setup:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e ".[dev]"

# two worker processes (pytest-xdist), one a core of the 2-core CI machine: 6.5 min instead of 12
test:
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m pytest -q -n 2 --dist worksteal

test-fast:
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m pytest -q -n 2 --dist worksteal -m "not slow"

demo:
	$(BIN)/tangle-gym demo --episodes 3

bench:
	$(BIN)/python benchmarks/bench_entanglement.py
	$(BIN)/python benchmarks/bench_world.py

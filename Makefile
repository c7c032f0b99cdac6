# The README's two commands, and little else. Each does all set-up on a fresh Debian machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.tapdem-installed
SOURCES := $(wildcard fortran/*.f90 tools/*.py python/tapdem/*.py python/tapdem/*.py.in python/tapdem/studies/*.py python/tapdem/studies/data/*.json python/tapdem/analysis/*.py) meson.build meson.options pyproject.toml .f2py_f2cmap

.PHONY: demo test bench clean toolchain

# pour and tap the demo scene (216 spheres, 20 taps): demo.h5 and its figures demo_*.png
demo: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/tapdem run inputs/demo.in -o demo.h5 --taps 20 --overwrite
	$(BIN)/tapdem plot demo.h5

test: $(STAMP)
	PATH="$(abspath $(BIN)):$$PATH" OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q tests

bench: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/tapdem bench --write docs/performance.md

toolchain:
	@command -v gfortran >/dev/null 2>&1 || { \
	  echo "gfortran not found: installing it with apt-get"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq gfortran; }

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q -U pip

$(STAMP): $(SOURCES) | toolchain $(BIN)/python
	$(BIN)/python -m pip install -q ".[test]"
	touch $(STAMP)

clean:
	rm -rf build .mesonpy-* $(VENV) demo.h5 demo_*.png demo_*.pdf .pytest_cache

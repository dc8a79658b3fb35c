# The two commands of the README. Each sets up its own virtual environment on first use
# (and again whenever pyproject.toml changes), so a fresh clone needs nothing else.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup study test build check bench lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

## The main job: build every FMU, check each one, run the paper's study on its defaults.
study: $(STAMP)
	$(BIN)/lctsim build
	$(BIN)/lctsim check
	$(BIN)/lctsim study

## The test suite (what .ci/run runs): builds the FMUs, then pytest (slow studies excluded).
test: $(STAMP)
	$(BIN)/lctsim build
	$(BIN)/python -m pytest -m "not slow"

build: $(STAMP)
	$(BIN)/lctsim build

check: $(STAMP)
	$(BIN)/lctsim build
	$(BIN)/lctsim check

bench: $(STAMP)
	$(BIN)/lctsim build
	$(BIN)/python benchmarks/bench_plant.py
	$(BIN)/python benchmarks/bench_estimators.py
	$(BIN)/python benchmarks/bench_cosim.py
	$(BIN)/python benchmarks/bench_native.py

clean:
	rm -rf fmus/*.fmu fmus/*.ssp fmus/*.so fmus/.build-state.json fmus/native results

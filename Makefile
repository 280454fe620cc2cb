# superball: `make demo` and `make test` work on a fresh machine (they call `make setup`).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo reproduce test test-slow lint typecheck format bench docs clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[dev]"
	touch $(STAMP)

demo: setup
	$(BIN)/superball sim --robot superball-v1 --terrain flat --controller roll --duration 30 --seed 0 --out runs/demo

reproduce: setup
	$(BIN)/superball reproduce --budget quick --out runs/reproduce --browser-check

test: setup
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy
	$(BIN)/python -m pytest -n 2 -q -m "not slow and not realtime"
	$(BIN)/python -m pytest -q -m "realtime and not slow"

test-slow: setup
	$(BIN)/python -m pytest -n 2 -q -m slow

docs: setup
	$(BIN)/python -m superball.cli.reference > docs/commands.md

lint: setup
	$(BIN)/ruff check src tests benchmarks

typecheck: setup
	$(BIN)/mypy

format: setup
	$(BIN)/ruff format src tests benchmarks
	$(BIN)/ruff check --fix src tests benchmarks

bench: setup
	$(BIN)/python benchmarks/bench_sim.py
	$(BIN)/python benchmarks/bench_landing.py
	$(BIN)/python benchmarks/bench_locomotion.py
	$(BIN)/python benchmarks/bench_estimation.py
	$(BIN)/python benchmarks/bench_mdgps.py
	$(BIN)/python benchmarks/bench_rl_env.py
	$(BIN)/python benchmarks/bench_io.py
	$(BIN)/python benchmarks/bench_sysid.py
	$(BIN)/python benchmarks/bench_runtime.py

clean:
	rm -rf $(VENV) runs .pytest_cache

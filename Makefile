# superball: `make demo` and `make test` work on a fresh machine (`make demo` installs the core, `make test` calls
# `make setup`, every extra).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
CORE := $(VENV)/.core-installed

.PHONY: setup demo reproduce test test-slow lint typecheck format bench docs clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[dev]"
	touch $(STAMP)

# the demo needs only the core install (no PyTorch, JAX or Ray); make setup adds every extra
$(CORE): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e .
	touch $(CORE)

demo: $(CORE)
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
	$(BIN)/python benchmarks/bench_paths.py
	$(BIN)/python benchmarks/bench_studies.py
	$(BIN)/python benchmarks/bench_landing.py
	$(BIN)/python benchmarks/bench_locomotion.py
	$(BIN)/python benchmarks/bench_estimation.py
	$(BIN)/python benchmarks/bench_mdgps.py
	$(BIN)/python benchmarks/bench_rl_env.py
	$(BIN)/python benchmarks/bench_rl_train.py
	$(BIN)/python benchmarks/bench_io.py
	$(BIN)/python benchmarks/bench_sysid.py
	$(BIN)/python benchmarks/bench_runtime.py

clean:
	rm -rf $(VENV) runs .pytest_cache

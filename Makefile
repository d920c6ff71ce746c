# pvreplay developer entry points. `make run` and `make test` work on a fresh machine
# (Python 3.11, pip, gcc): each creates .venv when missing and installs pvreplay into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.pvreplay-installed
SAMPLE := data/samples/inspection.mcap

.PHONY: run test lint bench samples reproduce default-model clean

# The install step also writes pvreplay's bytecode, as pip does for a wheel: an editable
# checkout is otherwise compiled at its first import, or at every run where
# PYTHONDONTWRITEBYTECODE is set.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/python -m compileall -q pvreplay
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/pvreplay run --out out --force --preset sim $(SAMPLE)

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check pvreplay tests benchmarks
	$(BIN)/ruff format --check pvreplay tests benchmarks
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_read.py --json

# Regenerate data/samples/*.mcap from their committed TOML configs (deterministic bytes).
samples: $(STAMP)
	$(BIN)/python -m pvreplay.commands.samples

# The paper's experiments in closed loop, as printed and under the authors' code (41 flights, about
# 4 min on 2 cores): out/reproduce/results.json,
# and the committed docs/reproduction.md with its figures in docs/figures/.
reproduce: $(STAMP)
	$(BIN)/pvreplay reproduce --out out/reproduce --force
	mkdir -p docs/figures
	cp out/reproduce/figures/*.png docs/figures/
	cp out/reproduce/reproduction.md docs/reproduction.md

# The Kalman model shipped with pvreplay: DMDc (and the UAV dynamics) identified on the
# bundled manual flight. The simulator never rolls or pitches, so wx, wy are left out.
default-model: $(STAMP)
	$(BIN)/pvreplay identify data/samples/manual.mcap --preset sim --inputs vx,vy,vz,wz --dynamics \
		--out out/default-model --model-out pvreplay/data/default_model.json --force

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache

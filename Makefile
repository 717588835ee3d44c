# Quick start: `make run` (the real-time bench on the embedded default fleet: the station, three
# emulated autopilots in a firmware-model process, real MAVLink over loopback UDP, 2x real time)
# and `make test`. `make lockstep` flies the same fleet in the deterministic lockstep simulation.
# Both create .venv and install the project into it on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out/paper-ideal

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

.PHONY: install run lockstep test bench figures mutation
install: $(STAMP)

run: $(STAMP)
	$(BIN)/gcs --speedup 2 --force --out $(OUT)

lockstep: $(STAMP)
	$(BIN)/gcs --lockstep --force --out $(OUT)

# One BLAS thread per process: the tests run many small numerical processes side by side, and
# OpenBLAS's threads then only contend (measured: a geodetic fit took 0.4-0.8 s instead of 2 ms
# on a loaded 2-core machine). Two pytest-xdist workers, one per core; the tests marked
# `realtime` all run on one of them (tests/conftest.py).
test: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2 --dist loadgroup

bench: $(STAMP)
	$(BIN)/python tools/bench_core.py

figures: $(STAMP)
	$(BIN)/python tools/plot_potentials.py --out out/figures

# Mutation testing (docs/mutation.md): mutmut on each module where a silent bug is
# dangerous, with that module's tests only; prints killed / total per module and writes
# out/mutation/scores.json. Not part of `make test`: it takes the better part of an hour on 2
# cores. One module: `$(BIN)/python tools/mutation.py gcs/guidance.py`.
MUTATION_STAMP := $(VENV)/.mutation-stamp
$(MUTATION_STAMP): $(STAMP) pyproject.toml
	$(BIN)/pip install -q -e '.[test,mutation]'
	touch $(MUTATION_STAMP)

mutation: $(MUTATION_STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python tools/mutation.py

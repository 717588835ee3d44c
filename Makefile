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
	$(BIN)/pip install -q -e '.[test,dev]'
	$(BIN)/gcs warmup --quiet
	touch $(STAMP)

.PHONY: install browser warmup run lockstep test check lint types layers wheel docs bench figures mutation
install: $(STAMP) browser

# The browser test of the live web view (tests/e2e/test_web_view.py) drives Debian's Chromium
# through Playwright (a test extra); as root, install it with apt-get when it is missing. Without
# it (not root, no package mirror) that test is skipped and says why.
browser:
	@command -v chromium >/dev/null 2>&1 || [ "$$(id -u)" != 0 ] || \
		{ apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null; } || \
		echo "make: chromium could not be installed; the browser test will be skipped"

# Fill numba's kernel cache and the design cache (hil/warmup.py), so the first flight after an
# install compiles nothing and designs nothing; `make install` runs it. Safe to run again.
warmup: $(STAMP)
	$(BIN)/gcs warmup

run: $(STAMP)
	$(BIN)/gcs --speedup 2 --force --out $(OUT)

lockstep: $(STAMP)
	$(BIN)/gcs --lockstep --force --out $(OUT)

# One BLAS thread per process: the tests run many small numerical processes side by side, and
# OpenBLAS's threads then only contend (measured: a geodetic fit took 0.4-0.8 s instead of 2 ms
# on a loaded 2-core machine). Two pytest-xdist workers, one per core; the tests marked
# `realtime` all run on one of them (tests/conftest.py). pytest's JUnit XML goes to out/junit.xml,
# and tools/test_report.py turns it into docs/generated/tests.md, the count and time the docs
# include; it prints nothing, so pytest's summary stays the last line, and pytest's exit code
# is the target's.
test: $(STAMP)
	rm -f out/junit.xml
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2 --dist loadgroup --junitxml=out/junit.xml; \
	status=$$?; if [ -s out/junit.xml ]; then $(BIN)/python tools/test_report.py out/junit.xml; fi; exit $$status

# The checks `.ci/run` makes before the tests; each fails CI on its own.
check: lint types layers docs wheel

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

types: $(STAMP)
	$(BIN)/mypy

layers: $(STAMP)
	$(BIN)/lint-imports

docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet --site-dir out/site

wheel: $(STAMP)
	PYTHON=$(BIN)/python tools/wheel_check.sh

# The benchmark harness (tools/bench.py, pyperf): start-up, warm loops, campaigns on 2 workers and
# the real-time station's CPU per vehicle, as one table against the speed targets; the raw
# values and the machine's state in out/bench/bench.json. BENCH_BASELINE=TREE (a checkout of an
# earlier commit) measures its start-up, campaigns and station in the same run; BENCH_ARGS are
# pyperf's (default --fast; --rigorous for more processes and values; --only campaign/ for one
# group).
BENCH_ARGS ?= --fast
bench: $(STAMP)
	mkdir -p out/bench && rm -f out/bench/bench.json
	$(BIN)/python tools/bench.py $(BENCH_ARGS) -o out/bench/bench.json $(if $(BENCH_BASELINE),--baseline $(BENCH_BASELINE))

figures: $(STAMP)
	$(BIN)/python tools/plot_potentials.py --out out/figures

# Mutation testing (docs/mutation.md): mutmut on each module where a silent bug is
# dangerous, with that module's tests only; prints killed / total per module and writes
# out/mutation/scores.json, and docs/generated/mutation-scores.json with the table the docs include
# (docs/generated/mutation.md). Not part of `make test`: it takes the better part of an hour on 2
# cores. One module: `$(BIN)/python tools/mutation.py gcs/guidance.py`.
MUTATION_STAMP := $(VENV)/.mutation-stamp
$(MUTATION_STAMP): $(STAMP) pyproject.toml
	$(BIN)/pip install -q -e '.[test,mutation]'
	touch $(MUTATION_STAMP)

mutation: $(MUTATION_STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python tools/mutation.py

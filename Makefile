# One entry point per job; each installs what it needs into .venv first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
MPLBACKEND ?= Agg
export MPLBACKEND

.PHONY: install demo test bench reproduce faults faults-realtime soak bound orbits protocol-doc clean

install: $(STAMP)

$(STAMP): requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/standoff launch configs/s3_occlusion.toml --check-sim

# The computing tests on two workers (one test file each at a time: a file's process runs share ports
# and fixtures) at nice +10, and beside them, at normal priority, the tests that run on the wall clock
# (real-time runs, leases, SITL); tests/suite.py says why. ARGS go to every stream (e.g. ARGS="-x").
test: $(STAMP)
	$(BIN)/python tests/suite.py $(ARGS)

protocol-doc: $(STAMP)
	$(BIN)/standoff protocol-doc -o docs/PROTOCOL.md

bench: $(STAMP)
	$(BIN)/standoff bench -o docs/BENCHMARKS.md

faults: $(STAMP)
	$(BIN)/standoff faults configs/s3_occlusion.toml -o docs/FAULTS.md

bound: $(STAMP) requirements-bound.lock
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements-bound.lock
	$(BIN)/python -m standoff.bound -o agents/guidance/data/bound.json

# The orbits the VVF follows between the holdable speed and fast_hi (standoff/orbit_library.py), ~6 min
orbits: $(STAMP) requirements-bound.lock
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements-bound.lock
	$(BIN)/python -m standoff.orbit_library -o agents/guidance/data/orbits.json

faults-realtime: $(STAMP)
	$(BIN)/standoff faults configs/s3_occlusion.toml --realtime -o docs/FAULTS.md

soak: $(STAMP)
	$(BIN)/standoff soak configs/s3_occlusion.toml --minutes 30 -o docs/SOAK.md

reproduce: $(STAMP)
	$(BIN)/standoff reproduce

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis

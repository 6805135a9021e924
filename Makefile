# One entry point per job; each installs what it needs into .venv first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
MPLBACKEND ?= Agg
export MPLBACKEND

.PHONY: install demo test bench reproduce faults faults-realtime soak bound clean

install: $(STAMP)

$(STAMP): requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/standoff launch configs/s3_occlusion.toml --check-sim

# The CPU-bound bulk runs in the background on two workers, one test file each at a time (a file's
# process runs share ports and fixtures), at nice 10. Beside it, at normal priority, the tests that
# assert on wall-clock timing (real-time runs, leases, SITL): they need little CPU (~0.5 core
# together, measured) but need it on time, which the lower priority of the bulk gives them; then the
# fault runner's lockstep kills. The bulk's output is printed when it ends; the exit code is the
# worst of the three.
TESTLOG := $(VENV)/test-bulk.log
test: $(STAMP)
	@bulk=; trap 'test -n "$$bulk" && kill $$bulk 2>/dev/null' INT TERM; \
	nice -n 10 $(BIN)/python -m pytest -q -p no:cacheprovider -n 2 --dist loadfile -m "not serial" --durations=25 \
	  > $(TESTLOG) 2>&1 & bulk=$$!; \
	echo "bulk of the suite running in the background (nice 10): log in $(TESTLOG)"; \
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "serial and not faults" --durations=10; rt=$$?; \
	$(BIN)/python -m pytest -q -m faults --durations=3; f=$$?; \
	wait $$bulk; b=$$?; bulk=; \
	echo "---- bulk of the suite ----"; cat $(TESTLOG); \
	echo "wall-clock tests: exit $$rt, fault runner: exit $$f, bulk: exit $$b"; \
	test $$rt -eq 0 && test $$f -eq 0 && test $$b -eq 0

bench: $(STAMP)
	$(BIN)/standoff bench -o docs/BENCHMARKS.md

faults: $(STAMP)
	$(BIN)/standoff faults configs/s3_occlusion.toml -o docs/FAULTS.md

bound: $(STAMP) requirements-bound.lock
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements-bound.lock
	$(BIN)/python -m standoff.bound -o agents/guidance/data/bound.json

faults-realtime: $(STAMP)
	$(BIN)/standoff faults configs/s3_occlusion.toml --realtime -o docs/FAULTS.md

soak: $(STAMP)
	$(BIN)/standoff soak configs/s3_occlusion.toml --minutes 30 -o docs/SOAK.md

reproduce: $(STAMP)
	$(BIN)/standoff reproduce

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis

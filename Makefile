# The newcomer's path: `make demo` and `make test` bootstrap .venv themselves.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean data lock fleet-data

LOCK   := requirements.lock

# pip compiles every installed module to bytecode one file at a time (30 of the 70 s a fresh venv
# took on a 2-core machine); compileall does the same on every core (-j 0).  As pip's, a file that
# does not compile is named and left to Python (it fails when imported, if ever).
$(STAMP): pyproject.toml $(LOCK)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --no-compile -c $(LOCK) -e '.[dev]'
	$(BIN)/python -m compileall -q -j 0 $(VENV)/lib || echo "compileall: the files named above do not compile (left to Python, as pip leaves them)"
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/sysid run pipelines/paper.toml

# every core (pytest-xdist); `.venv/bin/python -m pytest` alone runs the same tests in one process
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto

bench: $(STAMP)
	$(BIN)/python -m pip install -q -c $(LOCK) -e '.[dev,bench]'
	$(BIN)/python -m benchmarks

data: $(STAMP)
	$(BIN)/python -m sysid.sim.sample_data data

# The simulated fleet of pipelines/fleet.toml (10 vehicles x 20 flights, one with a degraded motor).
fleet-data: $(STAMP)
	$(BIN)/python -m sysid.sim.fleet data/fleet --vehicles 10 --flights 20 --jobs 2

clean:
	rm -rf build

# Re-resolve the newest versions pyproject.toml allows in a scratch venv, and pin them.
lock:
	rm -rf .venv-lock && $(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install -q -e '.[dev,bench]'
	{ echo "# Versions the test suite passed with (pip constraints: make installs with -c requirements.lock)."; \
	  echo "# Regenerate with 'make lock' after changing dependencies in pyproject.toml."; \
	  .venv-lock/bin/python -m pip freeze --exclude-editable; } > $(LOCK)
	rm -rf .venv-lock

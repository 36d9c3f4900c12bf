# actsync_ros: `make demo` sets everything up and runs the main job on the bundled sample;
# `make test` runs the test suite. Both create or reuse the virtual environment in .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.actsync-installed

.PHONY: demo test fuzz venv lint bench clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py package.xml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps robomimic==0.3.0
	@$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e . \
		> $(VENV)/install-editable.log 2>&1 || { cat $(VENV)/install-editable.log; exit 1; }
	@touch $(STAMP)

demo: $(STAMP)
	@bash scripts/demo.sh

test: $(STAMP)
	$(PY) -m pytest

# The long fuzz run: >= 1000 generated and mutated inputs per reader; counts in
# benchmarks/results/fuzz.json (the bounded run is part of `make test`).
FUZZ_EXAMPLES ?= 1000
fuzz: $(STAMP)
	ACTSYNC_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) ACTSYNC_FUZZ_REPORT=benchmarks/results/fuzz.json \
		$(PY) -m pytest test/fuzz -q
	@cat benchmarks/results/fuzz.json

lint: $(STAMP)
	$(VENV)/bin/ruff check actsync_ros test benchmarks
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(PY) benchmarks/bench_audit.py

clean:
	rm -rf build install log .pytest_cache

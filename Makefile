# actsync_ros: `make demo` sets everything up and runs the main job on the bundled sample;
# `make test` runs the test suite. Both create or reuse the virtual environment in .venv:
# the demo installs only the light set (requirements-core.txt: the audit and every offline
# reader), the tests everything (requirements.txt: ROS 2, simulator, learning, Ray, tests).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
CORE_STAMP := $(VENV)/.actsync-core
STAMP := $(VENV)/.actsync-installed
IFACE_STAMP := $(VENV)/.actsync-interfaces
# --no-compile: byte-compiling every installed module is most of an install's CPU time; Python
# compiles what is imported on first use instead
PIP := $(PY) -m pip install --quiet --disable-pip-version-check --no-compile

.PHONY: demo test fuzz venv lint bench clean browser

venv: $(STAMP) $(IFACE_STAMP)

# the light set and the project itself (editable); what `make demo` needs
$(CORE_STAMP): requirements-core.txt setup.py package.xml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) -r requirements-core.txt
	@$(PIP) --no-deps --no-build-isolation -e . > $(VENV)/install-editable.log 2>&1 || \
		{ cat $(VENV)/install-editable.log; exit 1; }
	@touch $(CORE_STAMP)

# everything, into the same .venv
$(STAMP): requirements.txt requirements-core.txt setup.py package.xml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) -r requirements.txt
	$(PIP) --no-deps robomimic==0.3.0
	@# the `datasets` client LeRobot loads with (test/io/test_lerobot_client.py); --no-deps: its
	@# own pins (fsspec, huggingface-hub) conflict with ours, and these are all it imports here
	$(PIP) --no-deps datasets==4.8.5 \
		huggingface-hub==0.35.3 pandas==2.3.3 pytz==2025.2 dill==0.4.0 multiprocess==0.70.18 \
		xxhash==3.6.0 requests==2.32.5 urllib3==2.5.0 certifi==2025.10.5 idna==3.11 \
		charset-normalizer==3.4.4 httpx==0.28.1 httpcore==1.0.9 h11==0.16.0 anyio==4.11.0 \
		sniffio==1.3.1
	@$(PIP) --no-deps --no-build-isolation -e . > $(VENV)/install-editable.log 2>&1 || \
		{ cat $(VENV)/install-editable.log; exit 1; }
	@touch $(CORE_STAMP) $(STAMP)

# tf2_msgs and control_msgs have no wheel on PyPI: their messages (interfaces/) are built into
# the .venv with the ROS 2 generators of requirements.txt, once (about a minute)
$(IFACE_STAMP): interfaces/*/package.xml interfaces/*/CMakeLists.txt interfaces/*/msg/*.msg \
		interfaces/wheel_targets.cmake scripts/build_interfaces.sh | $(STAMP)
	@bash scripts/build_interfaces.sh $(VENV)
	@touch $(IFACE_STAMP)

# a .venv that `make test` has filled needs nothing more for the demo
demo: $(if $(wildcard $(STAMP)),$(STAMP),$(CORE_STAMP))
	@bash scripts/demo.sh

# three workers (pytest-xdist) on two cores: many tests wait on DDS discovery, node processes
# and signals, and a third worker uses that time; one module per unit of work, the slowest
# first (test/conftest.py). Byte-code is written (__pycache__, ignored by git) so that the
# workers and the command-line processes the tests start compile each module once, not on
# every import, also where the environment sets PYTHONDONTWRITEBYTECODE
test: $(STAMP) $(IFACE_STAMP) browser
	env -u PYTHONDONTWRITEBYTECODE $(PY) -m pytest -n 3 --dist loadgroup --no-loadscope-reorder

# Headless Chromium for the dashboard and HTML-report browser tests (Debian's package).
# Installed only when missing and only as root; otherwise those tests skip and say why.
browser:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	  { if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	      { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	          --no-install-recommends chromium fonts-dejavu-core >/dev/null; } || \
	      echo "chromium could not be installed: the browser tests will skip"; \
	    else echo "chromium not found and not root: the browser tests will skip"; fi; }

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

# The README's commands. Every target sets up what it needs, so each works on a fresh machine.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test bench lint sysdeps sysdeps-test webdeps

$(STAMP): setup.cfg setup.py pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q -e '.[test]'
	# Compile the numba kernels into their on-disk cache now, so the first window's weights
	# arrive within the solve time rather than after a ~20 s compile.
	$(PY) -m medideform.core.compile_kernels
	touch $(STAMP)

sysdeps:
	bash scripts/system-deps.sh

# What only the tests need: Blender, Chromium and npm (the glTF and page readers).
sysdeps-test:
	bash scripts/system-deps.sh test

# npm packages of web/ (three.js, esbuild, the Khronos glTF validator) for the tests.
webdeps: sysdeps-test
	bash scripts/web-deps.sh

# Opens the window on the bundled synthetic heart with its heartbeat (a virtual screen if there is no display).
run: sysdeps $(STAMP)
	bash scripts/with-display.sh $(VENV)/bin/medideform gui $(ARGS)

# The house rules first (formatting, lint with line length on), then the whole suite.
test: sysdeps sysdeps-test webdeps lint
	bash scripts/with-display.sh $(PY) -m pytest -q -p no:cacheprovider $(PYTEST_ARGS)

# Every bench (bench/README.md), then issue 15's figures as ratios to baselines of the same run.
bench: $(STAMP)
	bash scripts/with-display.sh $(PY) bench/run_all.py $(BENCH_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/ruff check .

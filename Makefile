# Two commands on a fresh machine: `make demo` (the main job) and `make test`.
# Each creates the virtual environment on first use.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
OUT ?= out

.PHONY: demo test bench results install clean

$(VENV)/.installed: pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# Pin torch first so the CPU build is used (an unpinned torch pulls a multi-GB CUDA build).
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q ".[test,sweep,export]"
	touch $@

$(VENV)/.bench: $(VENV)/.installed
	$(PY) -m pip install -q ".[bench]"
	touch $@

install: $(VENV)/.installed

demo: $(VENV)/.installed
	$(PY) -m tour --out $(OUT)

# One worker per core (at most 4); a test file's tests share a worker, so its module fixtures are built once.
test: $(VENV)/.installed
	$(PY) -m pytest -q -n auto --maxprocesses 4 --dist loadfile

bench: $(VENV)/.bench
	$(PY) -m bench.all

# The README's figure commands rerun into docs/results and docs/img (they list what they rewrite; hours).
results: $(VENV)/.installed
	$(PY) -m bench.results --all

clean:
	rm -rf $(VENV) build *.egg-info

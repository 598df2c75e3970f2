# Two commands on a fresh machine: `make demo` and `make test`. Each sets up .venv first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
export MPLBACKEND ?= Agg
# one BLAS thread per process: on 2 shared cores, threaded BLAS on small matrices thrashes
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: setup demo test test-tier2 test-all lint bench clean slow

$(STAMP): pyproject.toml
	test -d $(VENV) || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch is pinned to the CPU build on local disk (other versions pull multi-GB CUDA builds)
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev,ray]'
	@$(BIN)/python -c "import mujoco, ctypes.util, sys; sys.exit(0)"
	@(ldconfig -p | grep -q libEGL_mesa.so.0) || (command -v apt-get >/dev/null && (apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 >/dev/null) || echo "warning: could not install EGL/OSMesa; rendering tests will be skipped" >&2)
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m tabular.demo

# the fast tier (at most 2 minutes here): unit, property, bad-input, quick known-answer tests
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -n 2 --dist loadgroup -m "not slow and not tier2"

# the second tier: the tests listed in tests/tier2.txt (each more than ~3 s)
test-tier2: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadgroup -m "tier2 and not slow"

# both tiers (what CI runs)
test-all: test test-tier2

slow: $(STAMP)
	$(BIN)/python -m pytest -m slow

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run_all

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache

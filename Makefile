# seamag — every target creates or refreshes .venv itself, so a fresh clone needs only python3.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= seamag-demo

.PHONY: install demo test bench format check clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Reinstall when the package metadata changes.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test]"
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/seamag demo --out $(OUT) --overwrite

# On every core (pytest-xdist), a test file per worker at a time: the docs examples of one page build on
# each other, and files share session fixtures (issue 22: 1.1x on the loaded 2-core machine, ~1.6x CPU-bound).
# Bytecode caching on even where the environment turns it off: else every seamag process a test starts
# compiles seamag's ~200 modules again (0.3 s each). BLAS on one thread per worker: with a worker on
# each core, OpenBLAS's spinning threads made a 3.5 s test take 46 s (the command line pins it too).
test: $(STAMP)
	bash tools/ensure-chromium.sh || true
	PYTHONDONTWRITEBYTECODE= OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 \
		$(BIN)/python -m pytest -q -n auto --dist loadfile

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test,bench]"
	-$(BIN)/python -m pip install --quiet --no-deps "magyc==1.0.0" "navlib==0.1.7"
	$(BIN)/python benchmarks/run_all.py

format: $(STAMP)
	$(BIN)/ruff format src tests benchmarks
	$(BIN)/ruff check --fix src tests benchmarks

# The import contract (layers, module-level imports, privates; docs/architecture.md), then lint.
check: $(STAMP)
	$(BIN)/python tools/check_imports.py src
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/ruff format --check src tests benchmarks tools

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache

# The two Quick-start commands: `make demo` (install, then plan the bundled example lake) and
# `make test` (install, then lint, type-check and run the whole test suite).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test lint bench browser clean

$(STAMP): pyproject.toml setup.py shared/planning/_core.pyx web/package-lock.json
	@command -v c++ >/dev/null || { echo "the planner's search core is C++: install a compiler" \
	  "(Debian: apt-get install g++) and run make again"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	npm --prefix web ci --no-audit --no-fund --loglevel=error
	touch $(STAMP)

install: $(STAMP)

demo: install
	$(BIN)/voyageur demo --serve --out-dir artifacts/demo-live

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy .
	$(BIN)/lint-imports

# The web map's tests drive Debian's Chromium (never a downloaded browser); the API's load
# tests drive Debian's wrk.
browser:
	@missing=""; command -v chromium >/dev/null || missing="chromium"; \
	command -v wrk >/dev/null || missing="$$missing wrk"; \
	[ -z "$$missing" ] || { \
	  echo "== installing Debian's$$missing for the web map's and the API's tests"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq $$missing >/dev/null; }

# Both cores: tests are spread over two workers, each taking the next test as it finishes.
test: lint browser
	$(BIN)/pytest -n 2 --dist worksteal --durations=15

bench: install
	$(BIN)/voyageur bench planner

clean:
	rm -rf $(VENV) artifacts .pytest_cache .mypy_cache .ruff_cache .hypothesis

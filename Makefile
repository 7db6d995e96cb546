# satcompass — two commands do everything: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
HOST   ?= 127.0.0.1
PORT   ?= 8000

.PHONY: venv venv-test run test lint typecheck pytest bench lock system-deps clean

# The runtime environment: created once, refreshed when the lock or pyproject changes.
$(VENV)/.installed: requirements/main.lock pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@$(BIN)/python -m pip install -q --disable-pip-version-check --upgrade "pip>=24"
	$(BIN)/python -m pip install -q --disable-pip-version-check -r requirements/main.lock
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-deps -e .
	@touch $@

$(VENV)/.installed-test: $(VENV)/.installed requirements/test.lock
	$(BIN)/python -m pip install -q --disable-pip-version-check -r requirements/test.lock
	@touch $@

venv: $(VENV)/.installed

venv-test: $(VENV)/.installed-test

# Debian packages the tests use for real (chromium for the browser tests, gpsd as a peer).
system-deps:
	@scripts/system-deps.sh

run: venv
	$(BIN)/satcompass serve --simulate --host $(HOST) --port $(PORT)

lint: venv-test
	$(BIN)/ruff check app tests bench scripts
	$(BIN)/ruff format --check app tests bench scripts
	@scripts/hadolint.sh $(BIN)

typecheck: venv-test
	$(BIN)/mypy

# The browser tests run in their own pytest process: Playwright's sync API leaves an event loop
# running in its worker, which would break every later test that calls asyncio.run().
pytest: venv-test system-deps
	$(BIN)/python -m pytest -n 2 --dist loadgroup --ignore=tests/browser
	$(BIN)/python -m pytest tests/browser

test: lint typecheck pytest

bench: venv-test system-deps
	$(BIN)/python -m bench

# Re-resolve the locks (needs the package index); commit the result.
lock: venv
	$(BIN)/python -m pip install -q uv
	$(BIN)/uv pip compile -q --python-version 3.11 --generate-hashes pyproject.toml -o requirements/main.lock
	$(BIN)/uv pip compile -q --python-version 3.11 --generate-hashes --extra test pyproject.toml -o requirements/test.lock

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache .hypothesis

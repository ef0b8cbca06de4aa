# armforge: `make run` starts the service, `make test` runs every test. Both install what they need.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install run test lint typecheck clean

$(STAMP): pyproject.toml scripts/system-deps.sh
	bash scripts/system-deps.sh
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip setuptools wheel
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

run: install
	PY=$(PY) bash scripts/serve.sh

test: install
	$(PY) -m ruff check armforge app worker tests
	$(PY) -m mypy
	$(PY) -m pytest -q

lint: install
	$(PY) -m ruff check armforge app worker tests

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache var

# Two commands for a fresh machine: `make test` and `make reproduce`.
# Both set everything up first through `make setup`.

VENV   ?= .venv
PYTHON ?= python3
PY     := $(VENV)/bin/python

.PHONY: setup test reproduce clean

setup: $(VENV)/.installed
	@$(PY) scripts/ensure_llvm.py

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	@touch $@

test: setup
	$(PY) -m pytest

reproduce: setup
	$(VENV)/bin/beamtracer reproduce

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis

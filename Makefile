# fieldplc — the two set-up commands of a fresh clone: `make run` and `make test`.
# Both create .venv and install the project into it when it is missing (or when
# pyproject.toml changed), and reuse it otherwise.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test bench clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev]'
	@touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/fieldplc run --realtime --seconds 30 --modbus-port 5020 --log out/soybean --plots out

test: $(STAMP)
	$(PY) -m pytest

bench: $(STAMP)
	$(VENV)/bin/fieldplc bench

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis

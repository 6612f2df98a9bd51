# fieldplc — the two set-up commands of a fresh clone: `make run` and `make test`.
# Both create .venv and install the project into it when it is missing (or when
# pyproject.toml changed), and reuse it otherwise.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test bench clean venv mutation soak

venv: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev]'
	@touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/fieldplc run --realtime --seconds 30 --modbus-port 5020 --log out/soybean --plots out

# both cores: each test file on one worker (a module's fixtures are computed once)
test: $(STAMP)
	$(PY) -m pytest -n 2 --dist loadfile

bench: $(STAMP)
	$(VENV)/bin/fieldplc bench

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis

# Mutation testing of plc/ (docs/testing.md): not part of `make test` or CI. The hypothesis
# profile `mutation` draws the same examples every run and does not shrink a failure.
MUTATION_STAMP := $(VENV)/.mutation-installed

$(MUTATION_STAMP): $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev,mutation]'
	@touch $(MUTATION_STAMP)

mutation: $(MUTATION_STAMP)
	rm -rf mutants
	HYPOTHESIS_PROFILE=mutation $(VENV)/bin/mutmut run --max-children 2
	$(PY) -m tests.mutation_report

# Hunting bugs in plc/ (docs/testing.md): the tests of plc/ and of its ST with ten times the
# examples of their properties (HYPOTHESIS_PROFILE=soak); not part of `make test` or CI.
SOAK_TESTS := tests/test_iec.py tests/test_analog.py tests/test_soybean_fbs.py \
	tests/test_soybean_program.py tests/test_boom_fbs.py tests/test_boom_program.py \
	tests/test_classifier_cases.py tests/test_plc_edges.py tests/test_st_fbs.py

soak: $(STAMP)
	HYPOTHESIS_PROFILE=soak $(PY) -m pytest -n 2 --dist loadfile $(SOAK_TESTS)

# Two commands on a fresh machine (Python 3.11 + make): `make run` and `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv run test lint bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c requirements.lock -e '.[test]'
	$(PY) scripts/compile_kernels.py
	touch $(STAMP)

# the console on the simulated deck: it asks which vehicle (scenario) drives on, the default leads to a ticket.
# DB / RUN_ARGS let a script keep its files elsewhere (scripts/tmux_inspection.sh).
DB       ?= station-log.sqlite
RUN_ARGS ?=
run: venv
	$(VENV)/bin/station console --sim --db $(DB) $(RUN_ARGS)

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports

# the tests run in TEST_WORKERS processes (pytest-xdist; 0 = in this process); a module whose tests share one
# station (pytest.mark.xdist_group) runs whole on one worker
TEST_WORKERS ?= 2
test: lint
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadgroup --durations=15

bench: venv
	$(PY) -m bench

clean:
	rm -rf $(VENV) build *.egg-info

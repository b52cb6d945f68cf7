# Two commands do all the set-up on a fresh machine (Python 3.11 with venv):
#   make run    creates .venv if missing, installs physim, runs the main job (quick default)
#   make test   creates .venv if missing, installs physim with its test extra, runs the tests
VENV ?= .venv
PY := $(VENV)/bin/python
PYTEST_ARGS ?= -q -n 2 --dist loadfile --no-loadscope-reorder

$(VENV)/.installed: pyproject.toml lab/package-lock.json
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	cd lab && npm ci --no-audit --no-fund --loglevel=error  # the study page's jsPsych (docs/lab.md)
	touch $@

.PHONY: run test bench
run: $(VENV)/.installed
	$(PY) -m experiments.reproduce --quick --out runs/quick

test: $(VENV)/.installed
	$(PY) -m pytest $(PYTEST_ARGS)

bench: $(VENV)/.installed
	$(PY) -m experiments.benchmark

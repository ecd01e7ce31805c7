# Every target creates and uses the local virtual environment .venv on first use.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test test-slow lint format grid bench clean mutation

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	# torch first, pinned: this is the CPU wheel the machine's pip resolves (an unpinned torch pulls CUDA).
	$(PY) -m pip install --quiet --disable-pip-version-check torch==2.13.0
	$(PY) -m pip install --quiet --disable-pip-version-check -c constraints.txt -e '.[test,ray,tensorboard,mutation]'
	touch $(STAMP)

## run: the project's main job (adapt the shipped DQN base to the 120 px rule)
run: $(STAMP)
	@if [ -f intersection_adapt/adapt.py ]; then \
		$(PY) -m intersection_adapt.adapt --base dqn --gap 120; \
	else \
		echo "make run: 'python -m intersection_adapt.adapt --base dqn --gap 120' is not built yet;" \
			"running the grid study's quick mode instead: python -m grid --quick --force"; \
		$(PY) -m grid --quick --force; \
	fi

## test: lint, then the fast test suite (what CI runs)
test: lint
	$(PY) -m pytest -m "not slow" -q -n auto

## test-slow: the long learning tests and the Ray fault test, kept out of CI (needs the ray extra,
## which every target installs)
test-slow: $(STAMP)
	$(PY) -m pytest -m slow -q

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: $(STAMP)
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

## grid: the full grid study (Tables 1 and 2, figures) into results/grid
grid: $(STAMP)
	$(PY) -m grid --out results/grid

## mutation: mutation testing of the core modules (mutmut; outside CI; docs/testing.md)
mutation: $(STAMP)
	# the compiled update's kernels run as plain Python, so that mutants of them take effect
	NUMBA_DISABLE_JIT=1 $(PY) -m mutmut run --max-children 2
	$(PY) -m mutmut results > mutation-results.txt; true

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache *.egg-info mutants

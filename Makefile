# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEFAULT_SCENARIO := rescue_line
DEMO_OUT := out

.PHONY: demo test results regression-update bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m models
	MPLBACKEND=Agg $(PY) -m scenarios solve $(DEFAULT_SCENARIO) --out $(DEMO_OUT)

test: $(STAMP)
	MPLBACKEND=Agg $(PY) -m pytest -q

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info $(DEMO_OUT)

results: $(STAMP)
	MPLBACKEND=Agg $(PY) -m scenarios solve all --out results --quiet
	# a comparison row solved but not verified (exit 3) is a finding its table and figures show
	MPLBACKEND=Agg $(PY) -m scenarios compare line --out results --quiet || test $$? -eq 3
	MPLBACKEND=Agg $(PY) -m scenarios compare circle --out results --quiet || test $$? -eq 3
	MPLBACKEND=Agg $(PY) -m scenarios controllability --out results --quiet
	MPLBACKEND=Agg $(PY) -m scenarios gaits table --hmax 50 200 --speed-curve --out results --quiet
	MPLBACKEND=Agg $(PY) -m scenarios gaits steering --hmax 50 200 --out results --quiet
	# a long move planned but not followed (exit 3) is a finding its figures show
	for s in long_line long_turn slalom waypoints long_line_200mT long_line_200mT_min_time; do \
	  MPLBACKEND=Agg $(PY) -m scenarios solve $$s --eps-study --out results --quiet || test $$? -eq 3 || exit 1; done
	MPLBACKEND=Agg $(PY) -m scenarios compare long_line --out results --quiet || test $$? -eq 3
	# the execution study: 100 draws per scenario and method (MPC: 4-12 s CPU a draw, ~25 min on 2 cores)
	MPLBACKEND=Agg $(PY) -m scenarios execute --out results --quiet
	MPLBACKEND=Agg nice -n 10 $(PY) -m scenarios sweep alpha0 --out results
	MPLBACKEND=Agg nice -n 10 $(PY) -m scenarios sweep gait_hmax --out results
	$(PY) -m scenarios readme --out results

regression-update: $(STAMP)
	$(PY) -m scenarios regression --update

# every default section of benchmarks/registry.py (python -m benchmarks --list), each into its results/benchmark*.json
bench: $(STAMP)
	MPLBACKEND=Agg $(PY) -m benchmarks

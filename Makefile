# Two commands do all the set-up: `make demo` and `make test`. Each creates the virtual
# environment on first use, with the tested versions of constraints.txt (torch's CPU build).
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: demo test test-slow lint docs bench clean

$(STAMP): pyproject.toml constraints.txt
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt torch==2.13.0
	$(PY) -m pip install -q -c constraints.txt -e ".[all]"
	$(PY) -m scara_gym.envs.compile_kernels
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/scara-pdm demo

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m pytest

test-slow: $(STAMP)
	$(PY) -m pytest -m slow || [ $$? -eq 5 ]

docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet

# the quick benchmarks (minutes); the long ones are run by hand (docs/benchmarks.md)
bench: $(STAMP)
	$(PY) benchmarks/env_step.py
	$(PY) benchmarks/electrical_cost.py
	$(PY) benchmarks/vector_scaling.py
	$(PY) benchmarks/recording_overhead.py
	$(PY) benchmarks/estimator_overhead.py
	$(PY) benchmarks/bo_vs_random.py

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

clean:
	rm -rf $(VENV) runs site .pytest_cache

# Every target creates and uses its own virtual environment in .venv (override with VENV=...).
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow lint bench tables sensor-data clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/enginecal demo --out work

test: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks scripts
	$(VENV)/bin/pytest -q -m "not slow"

test-slow: $(STAMP)
	$(VENV)/bin/pytest -q -m slow

bench: $(STAMP)
	$(PY) benchmarks/bench_cylinder.py
	$(PY) benchmarks/bench_sim.py
	$(PY) benchmarks/bench_testcell.py
	$(PY) benchmarks/bench_campaign.py
	$(PY) benchmarks/bench_surrogate.py

# Regenerates src/enginecal/physics/data/ from Cantera's NASA data (offline; needs cantera).
tables: $(STAMP)
	$(PY) -m pip install --quiet 'cantera>=3.0'
	$(PY) scripts/build_thermo_tables.py

# Regenerates the bundled default-engine sensor campaigns and sensors in
# src/enginecal/sensors/data/ (about an hour on 2 cores; resumes if interrupted).
sensor-data: $(STAMP)
	$(PY) scripts/build_sensor_data.py

clean:
	rm -rf $(VENV) work .pytest_cache

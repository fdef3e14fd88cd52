# The two set-up commands: `make demo` (the main job) and `make test`.
# Each creates .venv and installs what it needs; nothing else is assumed.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test docs lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,docs]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) build_fmus.py --kind all --out build/fmus
	$(VENV)/bin/auvcosim pack --out build/AUVUnfalsified.ssp
	$(VENV)/bin/auvcosim pack --fmu-dir build/fmus-c --out build/AUVUnfalsified-c.ssp
	$(VENV)/bin/auvcosim simulate build/AUVUnfalsified.ssp --output-file build/results/paper.csv --summary build/results/summary.json
	$(VENV)/bin/auvcosim simulate build/AUVUnfalsified-c.ssp --output-file build/results/paper_c.csv --summary build/results/summary_c.json
	$(VENV)/bin/auvcosim simulate build/AUVUnfalsified-c.ssp --interface plant=me --output-file build/results/paper_c_me.csv --summary build/results/summary_c_me.json
	$(VENV)/bin/auvcosim variants build/AUVUnfalsified.ssp
	$(VENV)/bin/auvcosim simulate build/AUVUnfalsified.ssp --variant waves --output-file build/results/waves.csv --summary build/results/waves_summary.json
	$(VENV)/bin/auvcosim simulate build/AUVUnfalsified.ssp --variant waves_baseline --output-file build/results/waves_baseline.csv --summary build/results/waves_baseline_summary.json
	$(VENV)/bin/auvcosim reproduce --output-dir build/reproduce --paper-cost --bank-study
	$(VENV)/bin/auvcosim verify build/AUVUnfalsified.ssp --output-dir build/verify
	$(VENV)/bin/auvcosim study --seeds 5 --output-dir build/study
	@echo "Reports: build/reproduce/index.html (bank study: build/reproduce/bank_study/index.html), build/verify/index.html and build/study/index.html"

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	$(PY) -m pytest

docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench]'
	$(PY) benchmarks/peers.py --json build/bench_peers.json --markdown build/bench_peers.md
	$(PY) benchmarks/run.py --json build/bench.json
	$(PY) benchmarks/campaign.py --json build/bench_campaign.json
	$(PY) benchmarks/c_fmus.py --json build/bench_c.json
	$(PY) benchmarks/ecos.py --json build/bench_ecos.json

clean:
	rm -rf build $(VENV)

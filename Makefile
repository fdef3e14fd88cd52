# The set-up commands. Each creates .venv and installs what it needs ('.[all,test,docs]': the core,
# the C toolchain, the campaign extra, the test tools and the docs site); nothing else is assumed.
#   make demo    the first run, a few minutes: FMUs (linux64), SSP, the paper's scenario in
#                every kind, verification, the reproduction report (without its section
#                "Beyond the paper"), the quick study
#   make study   the long runs: the whole reproduction report with the bank-size campaign
#                (reproduce --bank-study) and the full study (--seeds 5)
#   make test    ruff, mypy, pytest
#   make bench   the benchmarks (ratios measured side by side)
#   make clean   remove build/ and .venv
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
AUV    := $(VENV)/bin/auvcosim
STAMP  := $(VENV)/.installed
RES    := build/results

.PHONY: demo study test docs lint bench clean

$(STAMP): pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[all,test,docs]'
	touch $(STAMP)

demo: $(STAMP)
	$(AUV) build-fmus --kind all --platform linux64 --out build/fmus
	$(AUV) pack --out build/AUVUnfalsified.ssp
	$(AUV) pack --fmu-dir build/fmus-c --out build/AUVUnfalsified-c.ssp
	$(AUV) simulate build/AUVUnfalsified.ssp --output-file $(RES)/paper.csv --summary $(RES)/summary.json
	$(AUV) simulate build/AUVUnfalsified-c.ssp --output-file $(RES)/paper_c.csv --summary $(RES)/summary_c.json
	$(AUV) simulate build/AUVUnfalsified-c.ssp --interface plant=me --output-file $(RES)/paper_c_me.csv --summary $(RES)/summary_c_me.json
	$(AUV) variants build/AUVUnfalsified.ssp
	$(AUV) simulate build/AUVUnfalsified.ssp --variant waves --output-file $(RES)/waves.csv --summary $(RES)/waves_summary.json
	$(AUV) simulate build/AUVUnfalsified.ssp --variant waves_baseline --output-file $(RES)/waves_baseline.csv --summary $(RES)/waves_baseline_summary.json
	$(AUV) verify build/AUVUnfalsified.ssp --output-dir build/verify
	$(AUV) reproduce --output-dir build/reproduce --paper-cost --no-beyond
	$(AUV) study --quick --output-dir build/study-quick
	@echo "Reports: build/verify/index.html, build/reproduce/index.html, build/study-quick/index.html (make study: the full study and the bank-size campaign)"

study: $(STAMP)
	$(AUV) reproduce --output-dir build/reproduce --paper-cost --bank-study
	$(AUV) study --seeds 5 --output-dir build/study
	@echo "Reports: build/reproduce/index.html (bank study: build/reproduce/bank_study/index.html) and build/study/index.html"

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

# meshmark: every target sets up its own virtualenv on first use.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.meshmark-installed
KEYS ?=
WORKERS ?= 2
KEYS_ARG := $(if $(KEYS),--keys $(KEYS),)

.PHONY: install test test-slow lint bench bench-sweep operators drift reproduce-table1 reproduce-table2 reproduce-table2-ring1 reproduce-robust smoke compare fuzz fuzz-atheris clean

install: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	@# setuptools warns that an editable install reads the working tree: that is the point here
	PYTHONWARNINGS='ignore:Editable installation' $(PY) -m pip install --quiet -e '.[all,dev]'
	@# compile the numba kernels (cut passes, membership, ring-1 neighbourhood, Bezier patch, tail
	@# counts, cotangent edges and weights) once now: numba caches them
	MESHMARK_COMPILED=always $(PY) -W ignore -c "import meshmark; m = meshmark.data.load('bunny-small'); meshmark.embed(m, key='compile-spoa-kernel', scheme='spoa'); s = meshmark.get_scheme('spoa', operator='bezier'); s.detect(s.embed(m, 'compile-bezier-kernel')[0], 'compile-bezier-kernel')"
	@# and those that run only while numba is loaded, below the ring-1 kernel's size (a sweep's detection
	@# and its decimations, read off one run per marked mesh)
	$(PY) -W ignore -c "import attacks, meshmark, meshmark.compiled as c; c.preload(); m = meshmark.data.load('bunny-small'); meshmark.detect(m, 'compile-detection-kernels'); meshmark.detect(m, 'compile-detection-kernels', scheme='spoa-robust'); attacks.apply_attack_levels(m, 'simplify', [0.1, 0.2], [0, 0])"
	@# byte-compile the project now: with PYTHONDONTWRITEBYTECODE set, every command would compile it again
	$(PY) -m compileall -q meshmark attacks experiments
	@touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadfile

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

lint: $(STAMP)
	$(PY) -m ruff check meshmark attacks experiments tests benchmarks

# every speed figure of the project, each beside its ratio, in one run; the report is kept in
# results/bench/ (the sweeps at BENCH_KEYS keys; make bench-sweep runs a whole config)
BENCH_KEYS ?= 200
BENCH_OUT := results/bench/bench-$(shell date +%Y%m%d-%H%M%S).txt
bench: $(STAMP)
	@mkdir -p results/bench
	@( set -e; \
	  echo "== schemes"; OPENBLAS_NUM_THREADS=1 $(PY) benchmarks/bench_schemes.py; \
	  echo "== detection"; $(PY) benchmarks/bench_detect.py; \
	  echo "== sweep, eq 11"; $(PY) benchmarks/bench_sweep.py --config configs/table2-ring1.yaml --keys $(BENCH_KEYS); \
	  echo "== sweep, eq 14"; $(PY) benchmarks/bench_sweep.py --config configs/table2.yaml --keys $(BENCH_KEYS); \
	  echo "== a run killed half-way"; $(PY) benchmarks/bench_sweep.py --kill-at 0.5 ) 2>&1 | tee $(BENCH_OUT)
	@echo "report: $(BENCH_OUT)"

# a sweep against the decimator's own time for its decimations, in one run (CONFIG, KEYS, WORKERS)
CONFIG ?= configs/table2.yaml
bench-sweep: $(STAMP)
	$(PY) benchmarks/bench_sweep.py --config $(CONFIG) --workers $(WORKERS) $(KEYS_ARG)

operators: $(STAMP)
	$(VENV)/bin/meshmark operators --linearisation --survivors --out results/operators $(KEYS_ARG)

drift: $(STAMP)
	@mkdir -p results/drift
	$(VENV)/bin/meshmark drift --csv results/drift/table.csv

smoke: $(STAMP)
	$(VENV)/bin/meshmark run configs/smoke.yaml --workers $(WORKERS) $(KEYS_ARG)

reproduce-table1: $(STAMP)
	$(VENV)/bin/meshmark run configs/table1.yaml --workers $(WORKERS) $(KEYS_ARG)

reproduce-table2: $(STAMP)
	$(VENV)/bin/meshmark run configs/table2.yaml --workers $(WORKERS) $(KEYS_ARG)

reproduce-table2-ring1: $(STAMP)
	$(VENV)/bin/meshmark run configs/table2-ring1.yaml --workers $(WORKERS) $(KEYS_ARG)

reproduce-robust: $(STAMP)
	$(VENV)/bin/meshmark run configs/robust.yaml --workers $(WORKERS) $(KEYS_ARG)

compare: $(STAMP)
	$(VENV)/bin/meshmark run configs/compare.yaml --workers $(WORKERS) $(KEYS_ARG)

FUZZ_EXAMPLES ?= 20000
fuzz: $(STAMP)
	MESHMARK_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(PY) -m pytest -q -p no:cacheprovider tests/test_fuzz.py \
		-k "fuzzed or generated or lie" -s --hypothesis-show-statistics

fuzz-atheris: $(STAMP)
	$(PY) -m pip install --quiet atheris
	$(PY) tests/test_fuzz.py --atheris -atheris_runs=$(FUZZ_EXAMPLES) -timeout=2 -rss_limit_mb=2048 .fuzz-corpus

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache

# slipstudy: every target sets up .venv/ from the pinned lock first (rebuilt when the lock changes).
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-from-lock

.PHONY: study test test-slurm bench scale venv lint clean examples docs

venv: $(STAMP)

$(STAMP): requirements.lock
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet "pip==26.3"
	$(PY) -m pip install --quiet --no-deps -r requirements.lock
	$(PY) -m pip check
	touch $(STAMP)

study: $(STAMP)
	$(VENV)/bin/snakemake

# Two pytest workers, one test file each at a time (--dist loadfile: a module's shared snakemake
# run stays in one worker; in collection order, slow modules first: tests/conftest.py);
# TEST_WORKERS=0 runs the suite in this process.
TEST_WORKERS ?= 2

test: $(STAMP)
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

# The workflow on a real (single-node, localhost) SLURM cluster, compared with a local run; installs
# Debian's slurm-wlm + munge when missing (root). Opt-in: not part of `make test`.
test-slurm: $(STAMP)
	SLIPSTUDY_SLURM_TEST=1 $(PY) -m pytest -s -q tests/test_slurm.py

# Write every measured table/figure of README.md and docs/*.md (between their `generated` markers)
# from the example study's results (tests/test_example_study.py fails when the committed text differs).
docs: $(STAMP)
	$(VENV)/bin/snakemake
	$(PY) -m pipeline.docs --results-dir results --raw-dir raw

bench: $(STAMP)
	$(PY) -m pipeline.bench

lint: $(STAMP)
	$(VENV)/bin/snakemake --lint

# Regenerate the synthetic example drives in raw/ (not part of the default study target).
examples: $(STAMP)
	$(PY) -m pipeline.synth --out raw

clean:
	rm -rf results .snakemake

# The study's cost as the number of drives grows (synthetic drives in a temporary folder).
# A shorter list: make scale SCALE_N="1 8"
SCALE_N ?= 1 8 32 100
scale: $(STAMP)
	$(PY) -m pipeline.bench_scale --n $(SCALE_N)

# Front door. Every target bootstraps what it needs, idempotently.
PY      ?= python3
VENV    ?= .venv
BIN      = $(VENV)/bin
STAMP    = $(VENV)/.installed
export OPENBLAS_NUM_THREADS ?= 2

.PHONY: venv test demo bench schemas clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev]'
	$(BIN)/pip install -q --no-deps anny==0.6.2
	touch $(STAMP)

test: venv
	$(BIN)/python -m pytest -q tests

demo: venv
	$(BIN)/difface demo --out demo_out --force

bench: venv
	$(BIN)/python benchmarks/bench_engine.py
	$(BIN)/python benchmarks/audio_encoders.py
	$(BIN)/python benchmarks/bench_preview.py
	$(BIN)/python benchmarks/bench_e2e.py
	$(BIN)/python benchmarks/bench_bind.py
	$(BIN)/python benchmarks/bench_characters.py
	$(BIN)/python benchmarks/bench_blendshapes.py

schemas: venv
	$(BIN)/python -m pxr.Usd.usdGenSchema usd_schemas/schema.usda usd_schemas

clean:
	rm -rf demo_out .pytest_cache

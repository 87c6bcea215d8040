# Two commands on a fresh machine:  `make reproduce`  and  `make test`.
# Both create .venv on first use (idempotent: a stamp file skips the install when nothing changed).
PY      ?= python3.11
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
EXTRAS  := render,eval,rl,scale,integrations,bench,fast,dev
export SDL_VIDEODRIVER ?= dummy
export SDL_AUDIODRIVER ?= dummy
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export MPLBACKEND ?= Agg

.PHONY: install test test-fast reproduce suite lint bench lock clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[$(EXTRAS)]'
	@touch $(STAMP)

test: install
	$(BIN)/python -m ruff check .
	$(BIN)/python -m pytest -q

test-fast: install
	$(BIN)/python -m pytest -q -m "not slow"

reproduce: install
	$(BIN)/python -m baselines.reproduce --out results $(REPRODUCE_ARGS)

# The scenario studies (SPEC section 10) at their documented repeats; resumable (finished
# studies and cells are kept): see baselines/suite.py and results/suite/README.md.
suite: install
	$(BIN)/python -m baselines.suite --out results/suite

lint: install
	$(BIN)/python -m ruff check .
	$(BIN)/python -m ruff format --check .

bench: install
	$(BIN)/python -m benchmarks.step_rate --out results/bench

lock: install
	{ echo "# Full pinned lock used by \`make install\` as pip constraints (regenerate with \`make lock\`)."; \
	  echo "# torch 2.13.0 is the CPU build on this project's machines; any other version pulls CUDA wheels."; \
	  $(BIN)/python -m pip freeze --exclude-editable | sed 's/^torch==2.13.0+cpu$$/torch==2.13.0/'; } > constraints.txt

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis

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

.PHONY: install test test-fast reproduce suite sweep lint bench lock clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[$(EXTRAS)]'
	@touch $(STAMP)

test: install
	$(BIN)/python -m ruff check .
	SWARM_ENV_REQUIRE_EXTRAS=1 $(BIN)/python -m pytest -q

test-fast: install
	$(BIN)/python -m pytest -q -m "not slow"

reproduce: install
	$(BIN)/python -m baselines.reproduce --out results --bounds 20 $(REPRODUCE_ARGS)

# The scenario studies (SPEC section 10) at their documented repeats; resumable (finished
# studies and cells are kept): see baselines/suite.py and results/suite/README.md.
suite: install
	$(BIN)/python -m baselines.suite --out results/suite

# The α × β study of DVC (results/sweep_alpha_beta/README.md): ideal dynamics at Δt = 1 and
# 0.5 (750 s), then physics; resumable (finished cells are kept). SWEEP_ARGS: e.g.
# --backend ray --address HEAD:6379.
SWEEP_GRID := --grid alpha=0.5,0.6,0.7,0.8,0.9,0.95 beta=0.5,0.7,0.8,0.9,1.0 --repeats 100 \
	--mark alpha=0.9 beta=0.9
sweep: install
	$(BIN)/python -m baselines.sweep --out results/sweep_alpha_beta/ideal $(SWEEP_GRID) \
		--set dynamics=ideal $(SWEEP_ARGS)
	$(BIN)/python -m baselines.sweep --out results/sweep_alpha_beta/ideal_dt0.5 $(SWEEP_GRID) \
		--set dynamics=ideal dt=0.5 max_steps=1500 $(SWEEP_ARGS)
	$(BIN)/python -m baselines.sweep --out results/sweep_alpha_beta/physics $(SWEEP_GRID) \
		--set dynamics=physics $(SWEEP_ARGS)

lint: install
	$(BIN)/python -m ruff check .

bench: install
	$(BIN)/python -m benchmarks.step_rate --out results/bench

lock: install
	{ echo "# Full pinned lock used by \`make install\` as pip constraints (regenerate with \`make lock\`)."; \
	  echo "# torch 2.13.0 is the CPU build on this project's machines; any other version pulls CUDA wheels."; \
	  $(BIN)/python -m pip freeze --exclude-editable | sed 's/^torch==2.13.0+cpu$$/torch==2.13.0/'; } > constraints.txt

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis

# piezo-env: set-up, tests, demo. Every target builds .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test test-slow lint validate bench demo reproduce reproduce-closedloop bound clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev,sweep]'
	touch $(STAMP)

setup: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

validate: $(STAMP)
	$(BIN)/python -m piezo_env.validate --json runs/validate/validation.json --plots runs/validate

bench: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python benchmarks/bench_physics.py --json runs/bench/physics.json
	$(BIN)/python -m pip install --quiet gym-electric-motor
	$(BIN)/python benchmarks/bench_env.py --blas-threads 1 --json runs/bench/env.json

# The README's main command: set up, train the quick PPO config, evaluate it against the
# baselines, print the table and write the figures to runs/demo/.
demo: $(STAMP)
	rm -rf runs/demo
	$(BIN)/piezo-train --config configs/ppo_quick.yaml --out runs/demo
	$(BIN)/piezo-eval runs/demo --out runs/demo

# The learned-drive experiment: three training seeds each of configs/ppo_lift.yaml and
# configs/ppo_lower.yaml (the lifting seeds on one core, the lowering seeds on the other),
# their evaluation against every baseline in both directions, and the analysis of the
# learned-drive targets and of what the drives do; the results (CSV, JSON, Markdown,
# figures) go to results/. About 70 min on 2 cores (each lifting seed trains 32 M steps,
# about 22 min, each lowering seed 12 M and 6 M for its low-load policy, about 12 min).
# The lowering seeds' output goes to
# runs/reproduce/lower.log.
REPRO_SEEDS ?= 0 1 2
reproduce: $(STAMP)
	( for s in $(REPRO_SEEDS); do \
	  $(BIN)/piezo-train --config configs/ppo_lift.yaml --set seed=$$s \
	    --out runs/reproduce/lift_seed$$s || exit 1; \
	done ) & lift=$$!; \
	mkdir -p runs/reproduce; \
	( for s in $(REPRO_SEEDS); do \
	  $(BIN)/piezo-train --config configs/ppo_lower.yaml --set seed=$$s \
	    --out runs/reproduce/lower_seed$$s || exit 1; \
	done ) > runs/reproduce/lower.log 2>&1 & lower=$$!; \
	wait $$lift; a=$$?; wait $$lower; b=$$?; \
	if [ $$b != 0 ]; then tail -n 20 runs/reproduce/lower.log; fi; \
	[ $$a = 0 ] && [ $$b = 0 ]
	$(BIN)/piezo-eval $(foreach s,$(REPRO_SEEDS),runs/reproduce/lift_seed$(s)) \
	  $(foreach s,$(REPRO_SEEDS),runs/reproduce/lower_seed$(s)) --loads 0:7:8 \
	  --direction both --seeds 2 --out results
	$(BIN)/python -m agents.evaluation.analysis results

# The learned closed-loop controllers: three training seeds each of configs/ppo_position.yaml
# and configs/ppo_tracking.yaml, and their evaluation against the tuned PMD baselines and
# the jog heuristic on the fixed held-out sets, 8 dithered replicas per case
# (docs/closedloop.md), the final models of each run; the results (CSV, JSON, figures) go
# to results/closedloop/position/ and results/closedloop/tracking/, the studies' JSON to
# results/closedloop/. About 90 min (the trainings run one after another: ~6 min per
# position seed, ~20 min per tracking seed).
# CL_TRAIN_ARGS adds piezo-train options to every training (a quick check:
# make reproduce-closedloop CL_TRAIN_ARGS="--set total_timesteps=20000
# --set ppo.policy_warmup=0" CL_RUNS=runs/clq
# CL_RESULTS=runs/clq/results).
CL_SEEDS ?= 0 1 2
CL_TRACK_SEEDS ?= 0 1 2
CL_RUNS ?= runs/closedloop
CL_RESULTS ?= results/closedloop
CL_TRAIN_ARGS ?=
reproduce-closedloop: $(STAMP)
	@if [ -e $(CL_RUNS) ]; then \
	  echo "error: $(CL_RUNS) exists; move it away or pass CL_RUNS=<new dir> (earlier runs are never deleted)"; \
	  exit 2; fi
	for s in $(CL_SEEDS); do \
	  $(BIN)/piezo-train --config configs/ppo_position.yaml --set seed=$$s $(CL_TRAIN_ARGS) \
	    --out $(CL_RUNS)/position_seed$$s || exit 1; \
	done
	for s in $(CL_TRACK_SEEDS); do \
	  $(BIN)/piezo-train --config configs/ppo_tracking.yaml --set seed=$$s $(CL_TRAIN_ARGS) \
	    --out $(CL_RUNS)/tracking_seed$$s || exit 1; \
	done
	$(BIN)/piezo-eval $(foreach s,$(CL_SEEDS),$(CL_RUNS)/position_seed$(s)) --model final \
	  --replicas 8 --out $(CL_RESULTS)/position
	$(BIN)/piezo-eval $(foreach s,$(CL_TRACK_SEEDS),$(CL_RUNS)/tracking_seed$(s)) --model final \
	  --replicas 8 --out $(CL_RESULTS)/tracking
	$(BIN)/python -m agents.studies.settle_floor --json $(CL_RESULTS)/settle_floor.json
	$(BIN)/python -m agents.studies.tracking_floor --results $(CL_RESULTS)/tracking/results.json \
	  --json $(CL_RESULTS)/tracking_floor.json
	$(BIN)/python -m agents.studies.step_length --json $(CL_RESULTS)/step_length.json
	$(BIN)/python -m agents.studies.lift_overshoot --json $(CL_RESULTS)/lift_overshoot.json

# The speed ceiling of any open-loop drive under the driver limits (evidence on the targets):
# the free-tip ceiling estimate and a direct optimisation of four independent channel
# waveforms. About 5 min on 2 cores.
bound: $(STAMP)
	$(BIN)/python -m agents.studies.bound --friction slip --json results/bound.json

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache

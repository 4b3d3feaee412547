# multiamp: every command a user needs. The first target that needs Python creates
# .venv and installs requirements.txt into it; a stamp file makes that happen once,
# and again only when requirements.txt changes.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
RUN    ?= paper
ARGS   ?=

.DEFAULT_GOAL := help
.PHONY: help test test-fast train show eval play bench bench-ppo teachers data clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F ':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

$(STAMP): requirements.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q --upgrade pip
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt
	@touch $(STAMP)

test: $(STAMP)  ## run the whole test suite on 2 cores (a few minutes)
	$(PY) -m pytest -n 2 --dist loadfile

test-fast: $(STAMP)  ## the suite without the short training runs
	$(PY) -m pytest -n 2 --dist loadfile -m "not slow"

train: $(STAMP)  ## train the paper's setup on this CPU (preset `paper`), then evaluate it
	$(PY) multiamp.py train --preset paper --run-name $(RUN) $(ARGS)

show: $(STAMP)  ## print every setting `make train` would run and where each comes from
	$(PY) multiamp.py show paper $(ARGS)

eval: $(STAMP)  ## the skills table of runs/$(RUN)/checkpoint.pt -> runs/$(RUN)/eval.json
	$(PY) evaluate.py eval --run-name $(RUN) $(ARGS)

play: $(STAMP)  ## render runs/$(RUN) through walk, duck, stand, drive, sit -> play.gif, curves, policy.pt (GUI=1: live window)
	$(PY) evaluate.py play --run-name $(RUN) $(if $(GUI),--gui) $(ARGS)

bench: $(STAMP)  ## simulation throughput of the batched env (ARGS=train: what each training iteration costs)
	$(PY) bench.py $(ARGS)

$(VENV)/.bench-installed: tests/requirements-bench.txt $(STAMP)
	$(PY) -m pip install --disable-pip-version-check -q -r tests/requirements-bench.txt
	@touch $@

bench-ppo: $(VENV)/.bench-installed  ## ppo.py copied alone vs stable-baselines3: HalfCheetah-v5, Ant-v5, 3 seeds, 1M steps
	$(PY) tests/bench_ppo.py $(ARGS)

teachers: $(STAMP)  ## train the walk and stand-up teachers (runs/) and ship them to data/policies/
	$(PY) multiamp.py train --preset walk_teacher --run-name walk_teacher $(ARGS)
	$(PY) multiamp.py train --preset standup_teacher --run-name standup_teacher $(ARGS)
	$(PY) data/generate.py ship

data: $(STAMP)  ## regenerate the motion clips in data/ from the teachers in data/policies/ and the duck optimisation, and score the teachers against them
	$(PY) data/generate.py $(ARGS)

clean:  ## remove the virtual environment and caches (keeps runs/)
	rm -rf $(VENV) .pytest_cache __pycache__ tests/__pycache__

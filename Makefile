# Two commands, on a fresh machine:
#   make demo   set up .venv and run the main job on a small default
#   make test   set up .venv and run the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# The CPU build of torch, installed before the project so that the project's loose
# torch range is already met; a bare `torch` requirement would pull a CUDA build of several GB.
TORCH  ?= torch==2.13.0

.PHONY: setup demo test bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check "$(TORCH)"
	$(BIN)/pip install --quiet --disable-pip-version-check -e ".[dev]"
	touch $@

# The main job on a small default: the scripted baseline's figures, then a short ISO-MAGCG
# training run on navigation that ends by writing an evaluation replay (Rerun .rrd).
demo: setup
	$(BIN)/iso-mj env navigation --agents 4 --episodes 5 --policy heuristic
	$(BIN)/iso-mj train --scenario navigation --agents 4 --steps 2000 --eval-every 1000 \
		--record-every 2 --seed 0 --out runs/demo --set run.eval_episodes=3

test: setup
	$(BIN)/python -m pytest

bench: setup
	$(BIN)/python tools/bench.py

clean:
	rm -rf $(VENV) build *.egg-info

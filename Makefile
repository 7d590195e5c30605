# Two commands, on a fresh machine:
#   make demo   set up .venv from the lock and run the main job on a small default
#   make test   set up .venv from the lock and run the test suite
# And for maintainers:
#   make lock          refresh requirements.lock to the newest versions pyproject.toml allows
#   make test-latest   the newest versions the ranges allow, in a throwaway venv, then the suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
LOCK   := requirements.lock
# The CPU build of torch. The lock pins it (torch==2.13.0+cpu); on a machine whose pip does
# not already see that wheel, add PyTorch's CPU index: make test PIP_EXTRA="--extra-index-url
# https://download.pytorch.org/whl/cpu". A bare `torch` requirement would pull a CUDA build of GBs.
TORCH     ?= torch==2.13.0
PIP_EXTRA ?=
PIP       := --disable-pip-version-check $(PIP_EXTRA)
PIP_TOOLS ?= pip-tools==7.7.0

.PHONY: setup demo test test-latest lock bench clean

setup: $(VENV)/.installed

# Exactly the lock, every file checked against its hash; then the project itself, without
# resolving anything (--no-deps) and built with the locked setuptools (--no-build-isolation).
$(VENV)/.installed: $(LOCK) pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet $(PIP) --require-hashes --no-deps -r $(LOCK)
	$(BIN)/pip install --quiet $(PIP) --no-deps --no-build-isolation -e .
	$(BIN)/pip check
	touch $@

# The main job on a small default: the scripted baseline's figures, then a short ISO-MAGCG
# training run on navigation that ends by writing an evaluation replay (Rerun .rrd).
demo: setup
	$(BIN)/iso-mj env navigation --agents 4 --episodes 5 --policy heuristic
	$(BIN)/iso-mj train --scenario navigation --agents 4 --steps 2000 --eval-every 1000 \
		--record-every 2 --seed 0 --out runs/demo --force --set run.eval_episodes=3

test: setup
	$(BIN)/python -m pytest

# Refresh the lock on purpose: the newest versions pyproject.toml's ranges allow, torch held
# at the CPU build, every file hashed. Commit the new lock only with `make test` green on it.
# (pip-compile takes index options such as PIP_EXTRA's, not pip's --disable-pip-version-check.
# To add a dependency without moving the other pins, run the same line without --upgrade.)
lock:
	test -x .venv-lock/bin/pip-compile || ($(PYTHON) -m venv .venv-lock && .venv-lock/bin/pip install --quiet $(PIP) "$(PIP_TOOLS)")
	.venv-lock/bin/pip-compile --quiet $(PIP_EXTRA) --upgrade --upgrade-package '$(TORCH)' --extra dev \
		--generate-hashes --allow-unsafe --strip-extras --no-emit-index-url --no-emit-find-links \
		--output-file $(LOCK) pyproject.toml

# What the next registry move will bring: a throwaway venv with the newest versions the
# ranges allow (torch held at the CPU build), the versions that differ from the lock, then
# the suite on them.
LATEST := .venv-latest
test-latest:
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/pip install --quiet $(PIP) "$(TORCH)"
	$(LATEST)/bin/pip install --quiet $(PIP) --upgrade --upgrade-strategy eager -e ".[dev]"
	$(LATEST)/bin/pip freeze --exclude-editable | $(LATEST)/bin/python tools/lock_diff.py $(LOCK)
	ISO_MJ_UNLOCKED=1 $(LATEST)/bin/python -m pytest

bench: setup
	$(BIN)/python tools/bench.py

clean:
	rm -rf $(VENV) $(LATEST) .venv-lock build *.egg-info

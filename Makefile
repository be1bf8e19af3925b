# The two quickstart commands: `make run` and `make test`. Both build $(VENV) with Python >= 3.12.
#
# Every install goes through requirements.lock (exact pins, a pip constraints file), so `make run`,
# `make test` and `make bench` get the same version of every package, jax included, whichever runs
# first. `make lock` regenerates it from pyproject.toml in a fresh venv.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
LOCK := requirements.lock
# Stable-Baselines3 and torch: only for the SB3 baseline in benchmarks/ppo_throughput.py
SB3_LOCK := requirements-sb3.lock
# The extras `make lock` resolves together: one jax (the newest gymnax allows) for all of them
LOCK_EXTRAS := test,bench,profile
LOCK_VENV ?= /tmp/jaxdt-lock-venv
PIP = $(BIN)/python -m pip install -q -c $(LOCK)

.PHONY: venv install install-test install-bench install-sb3 run test bench reproduce-docs reproduce-docs-at lock clean

$(BIN)/python:
	@$(PY) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' || { \
	  echo "jaxdt needs Python >= 3.12 (found $$($(PY) --version 2>&1)); jaxlib 0.10.2 for 3.11 deadlocks on 2-core machines."; \
	  echo "Use pyenv (the repo's .python-version pins 3.12) or set PY=/path/to/python3.12."; exit 1; }
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

venv: $(BIN)/python

install: $(BIN)/python
	$(PIP) -e .

install-test: $(BIN)/python
	$(PIP) -e ".[test]"

install-bench: $(BIN)/python
	$(PIP) -e ".[bench]"

install-sb3: $(BIN)/python
	$(PIP) -c $(SB3_LOCK) -e ".[bench,sb3]"

run: install
	$(BIN)/jaxdt train

# Every test has a per-test timeout (pyproject); the whole suite is bounded too so a hang fails fast,
# with room for a machine well over twice as slow as the one the suite was last timed on (.ci/run's
# own bound is 87 min).
# One worker per core (pytest-xdist), a test file per worker at a time: module fixtures are built once;
# files are handed out longest first (tests/conftest.py), not by their number of tests.
test: install-test
	timeout 80m $(BIN)/python -m pytest -q --timeout=600 -n auto --dist loadfile --no-loadscope-reorder tests

bench: install-bench
	$(BIN)/python benchmarks/env_throughput.py

# What docs/results holds, at the sizes and seed counts it was run at (16 seeds for the headline
# claims, 8 for the secondary figures and studies), one experiment after another into $(OUT).
# About 4 hours on a 2-core machine; each experiment resumes from its cache under
# $(OUT)/.cache, so a stopped run is continued by running the target again. Then copy each
# folder's summary JSON to docs/results/ and its figure to docs/figures/, and run `jaxdt report`.
OUT ?= runs
# The README's claims first (the paper's figures), then the studies of docs/RESULTS.md only.
REPRODUCE_DOCS := \
  "convergence --size medium --seeds 16" "convergence --size medium --preset paper --seeds 16" \
  "schemes --size medium --seeds 16" "uav-throughput --size medium --seeds 16" \
  "trajectories --size medium --seeds 16" "heads --size medium --seeds 16" \
  "stackelberg --size full --seeds 8" "stackelberg --size long --seeds 8" \
  "jamming-power --size medium --seeds 8" "num-gus --size medium --seeds 8" \
  "twin --size medium --seeds 16" "convergence --size full --seeds 16" \
  "schemes-budget --size medium --seeds 8" "entropy --size medium --seeds 8" \
  "association --size medium --seeds 8" "max-weight --size medium --seeds 8" \
  "convergence --size medium --association max_weight --seeds 16" \
  "schemes --size medium --association max_weight --seeds 16" \
  "kappa --size medium --seeds 16"
reproduce-docs: install
	@for spec in $(REPRODUCE_DOCS); do \
	  echo "jaxdt reproduce $$spec --out $(OUT)"; $(BIN)/jaxdt reproduce $$spec --out $(OUT) || exit 1; \
	done

# The same list from one commit, so that every result file records it: `make reproduce-docs-at
# COMMIT=sha OUT=runs-sha` runs each experiment in a detached worktree of that commit (under
# .worktrees/, with this checkout's venv: `python -m jaxdt` from the worktree imports its code)
# and marks it finished under $(OUT)/.done, so a run stopped at any point (a session's end) is
# continued by the same command: finished experiments are skipped, the one in flight resumes
# from its cache.
reproduce-docs-at: install
	@test -n "$(COMMIT)" || { echo "make reproduce-docs-at needs COMMIT=sha"; exit 2; }
	@wt=$(abspath .worktrees)/$(COMMIT); out=$(abspath $(OUT)); py=$(abspath $(BIN))/python; \
	git worktree prune; [ -d $$wt ] || git worktree add --detach $$wt $(COMMIT) || exit 1; \
	for spec in $(REPRODUCE_DOCS); do \
	  tag=$$(echo "$$spec" | tr ' ' '_'); [ -f $$out/.done/$$tag ] && continue; \
	  echo "jaxdt reproduce $$spec --out $$out (at $(COMMIT))"; \
	  (cd $$wt && $$py -m jaxdt reproduce $$spec --out $$out) || exit 1; \
	  mkdir -p $$out/.done && touch $$out/.done/$$tag; \
	done

# A fresh venv, the package with every locked extra, then `pip freeze`: exact pins, no index URLs.
# The SB3 lock is resolved on top of it (a dry run: torch's wheels are not downloaded) and holds
# only what requirements.lock does not.
lock:
	@$(PY) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' || { echo "make lock needs Python >= 3.12"; exit 1; }
	rm -rf $(LOCK_VENV)
	$(PY) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install -q --upgrade pip
	$(LOCK_VENV)/bin/python -m pip install -q -e ".[$(LOCK_EXTRAS)]"
	{ echo "# Generated by \`make lock\` from pyproject.toml (extras: $(LOCK_EXTRAS)) with"; \
	  echo "# $$($(LOCK_VENV)/bin/python --version) on $$(uname -sm). Used as \`pip install -c $(LOCK)\`."; \
	  $(LOCK_VENV)/bin/python -m pip freeze --exclude-editable | LC_ALL=C sort -f; } > $(LOCK)
	$(LOCK_VENV)/bin/python -m pip install -q --dry-run --ignore-installed --report $(LOCK_VENV)/sb3.json \
	  -c $(LOCK) -e ".[sb3]"
	$(LOCK_VENV)/bin/python -c 'import json, re, sys; \
	  norm = lambda n: re.sub(r"[-_.]+", "-", n).lower(); \
	  locked = {norm(l.split("==")[0]) for l in open("$(LOCK)") if "==" in l}; \
	  got = [(i["metadata"]["name"], i["metadata"]["version"]) for i in json.load(open(sys.argv[1]))["install"]]; \
	  print("# Generated by `make lock`: what benchmarks/ppo_throughput.py'"'"'s SB3 baseline adds to $(LOCK)."); \
	  print("# Used as `pip install -c $(LOCK) -c $(SB3_LOCK)` (make install-sb3)."); \
	  [print(f"{n}=={v}") for n, v in sorted(got, key=lambda x: norm(x[0])) if norm(n) not in locked | {"jaxdt"}]' \
	  $(LOCK_VENV)/sb3.json > $(SB3_LOCK)

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis

# riskloco: two commands do everything. `make demo` runs the main job, `make test` the tests.
# Both create .venv when missing and install the project from its own files: the exact
# versions in requirements.lock (the whole tree, every extra), the project's ranges in
# pyproject.toml. `make lock` refreshes the lock, `make test-latest` tries the newest versions
# the ranges allow, `make doctor` prints the installed versions against the lock.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
LOCK    := requirements.lock
# torch is pinned (a CPU build lies on this machine's disk; an unpinned torch pulls a
# multi-GB CUDA build); the lock holds the same pin, pyproject.toml keeps a range.
TORCH   ?= torch==2.13.0
EXTRAS  := dev,ray,peers

.PHONY: demo test test-slow test-warp test-cluster warp-deps gpu-check test-latest install-check lint format install render-deps clean bench robot-deps robot-deps-optional lock doctor

$(STAMP): pyproject.toml Makefile $(LOCK)
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c $(LOCK) "$(TORCH)"
	$(BIN)/pip install -q -c $(LOCK) -e ".[$(EXTRAS)]"
	@touch $(STAMP)

# The lock: uv's resolver over pyproject.toml with every extra, for CPython 3.11 on x86-64
# Linux, with torch taken from the pin above (the local CPU wheel's +cpu label is dropped so
# the same line installs PyPI's build elsewhere). Commit the result with the tests run on it.
LOCK_PLATFORM ?= x86_64-manylinux_2_28
lock:
	@command -v uv >/dev/null || $(PY) -m pip install -q uv
	echo "$(TORCH)" > .lock-constraints.txt
	uv pip compile pyproject.toml --all-extras --python-version 3.11 \
	  --python-platform $(LOCK_PLATFORM) --find-links /opt/wheels --no-annotate \
	  --no-header -c .lock-constraints.txt -o $(LOCK).tmp
	{ echo "# riskloco's locked dependency tree (every extra). Made by \`make lock\`; do not edit."; \
	  sed 's/+cpu$$//' $(LOCK).tmp; } > $(LOCK)
	rm -f $(LOCK).tmp .lock-constraints.txt
	@echo "riskloco: $(LOCK) has $$(grep -c '==' $(LOCK)) pins"

doctor: $(STAMP)
	@$(BIN)/python -m riskloco.doctor --lock $(LOCK)

# The newest versions pyproject.toml's ranges allow (torch stays at $(TORCH): a newer torch is
# a multi-GB CUDA download here), in a venv of their own, then the suite.
LATEST_VENV ?= /tmp/riskloco-latest
test-latest:
	rm -rf $(LATEST_VENV)
	$(PY) -m venv $(LATEST_VENV)
	$(LATEST_VENV)/bin/pip install -q --upgrade pip
	$(LATEST_VENV)/bin/pip install -q "$(TORCH)"
	echo "$(TORCH)" > $(LATEST_VENV)/torch-pin.txt
	$(LATEST_VENV)/bin/pip install -q --upgrade --upgrade-strategy eager \
	  -c $(LATEST_VENV)/torch-pin.txt -e ".[$(EXTRAS)]"
	-$(LATEST_VENV)/bin/python -m riskloco.doctor --lock $(LOCK)
	$(LATEST_VENV)/bin/python -m pytest -q -x -p no:cacheprovider

install: $(STAMP)

# Offscreen rendering (riskloco play, videos in the demo) needs an EGL/Mesa backend; on a
# Debian machine where we are root this installs it, elsewhere videos are skipped.
GL_PKGS := libegl1 libegl-mesa0 libopengl0 libgl1-mesa-dri
render-deps: $(STAMP)
	@$(BIN)/python -c "import riskloco.sim.render as r; r.check_backend()" 2>/dev/null || \
	  ( (command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ] && \
	     apt-get update -qq && apt-get install -y -qq $(GL_PKGS) >/dev/null) || \
	    echo "riskloco: no OpenGL backend; videos are skipped (install $(GL_PKGS))" )

# Robot deployment (riskloco deploy / sim-bridge, docs/deploy.md): Debian's Cyclone DDS 0.10.2,
# the cyclonedds==0.10.2 binding built from its sdist against it (CYCLONEDDS_HOME is a prefix
# of symlinks, as Debian splits include/, lib/<multiarch>/ and bin/), then riskloco[robot].
# Idempotent: does nothing when the binding and Unitree's SDK already import.
# robot-deps-optional (run by `make test`) tries it and lets the DDS tests skip if it fails.
DDS_HOME := $(abspath $(VENV))/cyclonedds-home
robot-deps: $(STAMP)
	@if $(BIN)/python -c "import cyclonedds.domain, unitree_sdk2py.idl.unitree_go.msg.dds_" 2>/dev/null; then \
	  echo "riskloco: robot deps present (cyclonedds, unitree_sdk2py)"; \
	else set -e; \
	  if [ ! -f /usr/include/dds/dds.h ]; then \
	    if command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
	      apt-get update -qq && apt-get install -y -qq cyclonedds-dev >/dev/null; \
	    else echo "riskloco: needs Cyclone DDS 0.10.2 (Debian: apt-get install cyclonedds-dev)" >&2; exit 1; fi; \
	  fi; \
	  lib=$$(dirname "$$(ls /usr/lib/*/libddsc.so /usr/lib/libddsc.so 2>/dev/null | head -n1)"); \
	  mkdir -p $(DDS_HOME); ln -sfn /usr/include $(DDS_HOME)/include; \
	  ln -sfn "$$lib" $(DDS_HOME)/lib; ln -sfn /usr/bin $(DDS_HOME)/bin; \
	  CYCLONEDDS_HOME=$(DDS_HOME) $(BIN)/pip install -q -c $(LOCK) -e ".[robot]"; \
	  echo "riskloco: robot deps installed (riskloco[robot])"; \
	fi

robot-deps-optional: $(STAMP)
	@$(MAKE) --no-print-directory robot-deps || { \
	  echo "" >&2; \
	  echo "########################################################################" >&2; \
	  echo "# riskloco: THE ROBOT EXTRA COULD NOT BE INSTALLED (make robot-deps failed)" >&2; \
	  echo "# The DDS tests in tests/deploy will SKIP: deploy and sim-bridge are untested." >&2; \
	  echo "########################################################################" >&2; \
	  echo "" >&2; }

demo: $(STAMP) render-deps
	$(BIN)/riskloco demo

test: $(STAMP) robot-deps-optional
	@$(BIN)/python -m riskloco.doctor --lock $(LOCK) || true
	$(BIN)/ruff check riskloco tests benchmarks scripts
	$(BIN)/ruff format --check riskloco tests benchmarks scripts
	$(BIN)/python -m pytest -q -x

# A non-editable install into a fresh venv, then every command (bench included) from outside
# the source tree: --help and a tiny run each (.ci/install_smoke.sh; about 6 min on 2 cores).
CHECK_VENV ?= /tmp/riskloco-install-check
install-check:
	rm -rf $(CHECK_VENV)
	$(PY) -m venv $(CHECK_VENV)
	$(CHECK_VENV)/bin/pip install -q -c $(LOCK) "$(TORCH)"
	$(CHECK_VENV)/bin/pip install -q -c $(LOCK) . && rm -rf build
	RISKLOCO=$(CHECK_VENV)/bin/riskloco .ci/install_smoke.sh

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

# The MuJoCo Warp engine (--env.sim.backend warp) against mujoco.batch on Warp's CPU device
# (tests/sim/test_warp.py; installs riskloco[warp] from the lock; the first run compiles
# Warp's kernels, about 1.5 min on 2 cores, cached under ~/.cache/warp).
warp-deps: $(STAMP)
	@$(BIN)/python -c "import mujoco_warp, warp" 2>/dev/null || $(BIN)/pip install -q -c $(LOCK) -e ".[warp]"

test-warp: warp-deps
	CUDA_VISIBLE_DEVICES="" $(BIN)/python -m pytest -q -m warp tests/sim/test_warp.py

# On a machine with an NVIDIA GPU: the parity tests on CUDA, bench env at 4096 and 8192 worlds
# (CUDA graph), a short bench walk; figures to benchmarks/gpu_check.{json,md}. Without a GPU
# it says so and exits 3. See docs/warp.md.
gpu-check: warp-deps
	$(BIN)/python scripts/gpu_check.py --out benchmarks/gpu_check

# A sweep across two Ray nodes started as separate processes, one killed mid-trial (about 2 min)
test-cluster: $(STAMP)
	$(BIN)/python -m pytest -q -s -m cluster tests/sweep/test_cluster.py

bench: $(STAMP)
	$(BIN)/riskloco bench env

lint: $(STAMP)
	$(BIN)/ruff check riskloco tests benchmarks scripts

format: $(STAMP)
	$(BIN)/ruff format riskloco tests benchmarks scripts
	$(BIN)/ruff check --fix riskloco tests benchmarks scripts

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache

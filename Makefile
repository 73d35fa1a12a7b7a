# StreamPI — the two set-up commands are `make run` and `make test`; both work on a fresh machine.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: run test test-fast venv sysdeps bench check-lerobot clean

# Debian packages: Mesa EGL for offscreen MuJoCo rendering, Chromium for the dashboard test.
SYS_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 chromium ffmpeg
sysdeps:
	@missing=""; for p in $(SYS_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends $$missing; \
	fi

$(STAMP): requirements.txt pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -r requirements.txt
	$(BIN)/pip install -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

venv: $(STAMP)

test: venv sysdeps
	$(BIN)/python -m pytest -q tests

test-fast: venv
	$(BIN)/python -m pytest -q -m "not slow and not stack and not browser" tests

run: venv sysdeps
	$(BIN)/streampi launch launch/sim.toml

bench: venv
	$(BIN)/streampi bench all

# Reads datasets from `streampi record` with LeRobot's own reader (lerobot-dataset 0.4.4) in a separate
# venv with its exact pins (torch pinned as 2.13.0+cpu: never a CUDA build); not part of `make test`.
check-lerobot: venv sysdeps
	@$(PY) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' || { echo "check-lerobot needs Python 3.11 as $(PY)"; exit 1; }
	test -x .venv-lerobot/bin/python || $(PY) -m venv .venv-lerobot
	cmp -s scripts/check_lerobot.requirements.txt .venv-lerobot/.installed || { \
	  nice -n 10 .venv-lerobot/bin/pip install -q --no-deps -r scripts/check_lerobot.requirements.txt && \
	  .venv-lerobot/bin/pip check && cp scripts/check_lerobot.requirements.txt .venv-lerobot/.installed; }
	nice -n 10 $(BIN)/python scripts/check_lerobot.py --lerobot-python .venv-lerobot/bin/python

clean:
	rm -rf $(VENV) .venv-lerobot .pytest_cache

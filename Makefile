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

clean:
	rm -rf $(VENV) .pytest_cache

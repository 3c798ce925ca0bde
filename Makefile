# Two fresh-machine commands (see README): `make demo` and `make test`.
# Each creates its own virtual environment under .venv and installs into it.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test bench clean system-packages

# Debian packages the tests use, installed once (a no-op when present): the
# Chromium that GUMI's browser tests drive (Playwright cannot download its own
# browser here) and Xvfb, under which the cameras draw with the GL renderer.
# libusb-1.0-0 and libudev1: the system libraries pyrealsense2's wheel links
# against (the hardware extra; its camera tests run in the suite).
CHROMIUM := /usr/lib/chromium/chromium
FONTS := /usr/share/fonts/truetype/liberation

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.installed: pyproject.toml setup.py | $(BIN)/python
	$(BIN)/pip install -q -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml setup.py | $(BIN)/python
	$(BIN)/pip install -q -e ".[test,data,gumi,gym,ft,scale,hardware,hardware-test]"
	touch $@ $(VENV)/.installed

demo: $(VENV)/.installed
	@$(BIN)/showharness sim --scenario diagrams/franka_sim.yaml --task block_to_plate --policy oracle --seed 0; \
	status=$$?; echo; echo "showharness is installed in $(VENV): run 'source $(VENV)/bin/activate' to put it on your PATH"; \
	exit $$status

system-packages:
	@if [ ! -x $(CHROMIUM) ] || [ ! -d $(FONTS) ] || ! command -v Xvfb >/dev/null \
	    || ! ldconfig -p | grep -q 'libusb-1.0.so.0 ' || ! ldconfig -p | grep -q 'libudev.so.1 '; then \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
			chromium fonts-liberation xvfb libusb-1.0-0 libudev1; \
	fi

# --durations: each run names its slowest tests, where the suite's time goes.
test: $(VENV)/.installed-test system-packages
	$(BIN)/python -m pytest -q --durations=25

bench: $(VENV)/.installed
	$(BIN)/python bench/bench_closed_loop.py --seeds 20

clean:
	rm -rf $(VENV) runs

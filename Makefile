# The two commands of the README: `make demo` and `make test`.
# Both set the workspace up first (idempotent; seconds when nothing changed).
SHELL := /bin/bash
.DEFAULT_GOAL := help
PYTHON ?=

.PHONY: help setup test lint demo lock clean

help:
	@echo "make demo    set up, then run the demo (writes out/demo/)"
	@echo "make test    set up, then lint and run every test (pytest + colcon test)"
	@echo "make setup   system packages, .venv, colcon build (idempotent)"
	@echo "make lint    ruff check + ruff format --check"
	@echo "make lock    re-pin requirements/constraints.txt from requirements.txt"
	@echo "make clean   remove build/, install/, log/, out/ (keeps .venv/)"

setup:
	@PYTHON=$(PYTHON) bash scripts/setup.sh

test: setup
	@bash scripts/run_tests.sh

lint: setup
	@bash scripts/run_tests.sh --lint-only

demo: setup
	@bash scripts/demo.sh

lock:
	@bash scripts/lock.sh

clean:
	rm -rf build install log out

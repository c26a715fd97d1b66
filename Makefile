# keyhole-targeting — the commands a user types (see README.md).
SHELL := /bin/bash
.DEFAULT_GOAL := help
PYTEST_ARGS ?=
LINT_PATHS := ros_ws/src test bench conftest.py $(wildcard scripts/*.py)

.PHONY: help setup lint test demo bench clean

help:
	@echo "make setup   create .venv, install pinned dependencies, build ros_ws (idempotent)"
	@echo "make demo    bring up the graph, calibrate, run targeting goals, record a bag"
	@echo "make lint    ruff check of every Python file (ruff.toml)"
	@echo "make test    setup if needed, lint, then run every test"
	@echo "make bench   run every benchmark and print one table"
	@echo "make clean   remove ros_ws build output (keeps .venv)"

setup:
	@scripts/setup

lint: setup
	@scripts/ros ruff check $(LINT_PATHS)

# Two phases: the pure tests on both cores, then the graph tests one at a time (each starts
# real nodes and wants the machine); exit code 5 (nothing collected) is fine for a phase.
test: setup lint
	@scripts/ros python -m pytest -m "not graph" -n 2 $(PYTEST_ARGS); rc=$$?; [ $$rc -eq 0 ] || [ $$rc -eq 5 ] || exit $$rc; \
	scripts/ros python -m pytest -m graph $(PYTEST_ARGS); rc=$$?; [ $$rc -eq 0 ] || [ $$rc -eq 5 ] || exit $$rc

demo: setup
	@scripts/ros python -m targeting_bringup.demo

bench: setup
	@scripts/ros python -m bench $(BENCH_ARGS)

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log

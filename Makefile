# One entry point for routine tasks. `make help` lists them.
PY := .venv/bin/python
OUT ?= out

.PHONY: help setup demo test lint format codegen gallery bench-executor

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

setup:  ## install system packages, .venv, torch (CPU) and the project
	bash scripts/setup.sh

demo: setup  ## the main job: a full pick in the embedded stack, picture in out/
	$(PY) -m orchestrator.cli pick --prompt "green apple" --seed 5 --out $(OUT)

test: setup lint  ## lint, then the whole test suite
	$(PY) -m pytest -q

lint:  ## ruff lint + format check
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .

format:  ## apply ruff's formatting and fixes
	.venv/bin/ruff check --fix .
	.venv/bin/ruff format .

codegen:  ## regenerate scgrasp/api from protos/
	$(PY) tools/codegen.py

gallery:  ## picture of the procedural object families
	$(PY) -m scgrasp.objects.gallery --out docs/gallery.png

bench-executor:  ## executor timings and oracle success rate -> benchmarks/results/
	$(PY) -m benchmarks executor

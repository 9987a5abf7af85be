# ReachAssist. The README's two commands: `make run` and `make test`.
SHELL := /bin/bash
.DEFAULT_GOAL := help

# uv may fetch a managed Python when the machine has none in requires-python's range; set
# UV_PYTHON_DOWNLOADS=never (or manual) yourself to forbid it.
# trust the machine's certificate store (sites that inspect TLS add their CA there)
export UV_SYSTEM_CERTS ?= 1
# scripts/bootstrap-uv.sh links uv here when the machine has none (PEP 668 systems included)
export PATH := $(CURDIR)/.bootstrap/bin:$(HOME)/.local/bin:$(PATH)
UV ?= uv
HOST ?= 127.0.0.1
PORT ?= 8000
PYTEST_ARGS ?=

.PHONY: help uv install native native-optional frontend client run test lint format bench migrate clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-8s %s\n", $$1, $$2}'

uv:  ## use the machine's uv, or install it (pipx, else a private venv in .bootstrap/)
	@bash scripts/bootstrap-uv.sh

install: uv  ## create .venv exactly as uv.lock says
	$(UV) sync --frozen --compile-bytecode

native: install  ## compile the 1 kHz loop with mypyc (build/native; skipped when current)
	$(UV) run --frozen python scripts/build_native.py

native-optional: install
	$(UV) run --frozen python scripts/build_native.py --optional

frontend: install  ## install the dashboard's locked npm packages and build it (frontend/dist)
	cd frontend && { [ node_modules/.package-lock.json -nt package-lock.json ] || npm ci --no-audit --no-fund; } && npm run build

client: install  ## regenerate the dashboard's API client from the OpenAPI schema
	$(UV) run --frozen reachassist openapi --out frontend/openapi.json
	cd frontend && { test -d node_modules || npm ci --no-audit --no-fund; } && npm run client

migrate: install  ## apply database migrations
	$(UV) run --frozen reachassist db upgrade

run: native-optional frontend  ## install, build the dashboard, migrate and serve on http://$(HOST):$(PORT) (SQLite default)
	$(UV) run --frozen reachassist serve --demo --host $(HOST) --port $(PORT)

test: install  ## install test needs and run the whole suite
	bash scripts/test.sh $(PYTEST_ARGS)

lint: install  ## ruff check, ruff format --check, mypy; Biome on the dashboard's TypeScript
	$(UV) run --frozen ruff check .
	$(UV) run --frozen ruff format --check .
	$(UV) run --frozen mypy
	cd frontend && { test -d node_modules || npm ci --no-audit --no-fund; } && npm run lint

format: install  ## apply ruff's and Biome's formatting and fixes
	$(UV) run --frozen ruff format .
	$(UV) run --frozen ruff check --fix .
	cd frontend && { test -d node_modules || npm ci --no-audit --no-fund; } && npm run format

bench: native  ## controller and simulator benchmarks (figures in bench/README.md)
	$(UV) run --frozen python -m bench.controller_ticks
	$(UV) run --frozen python -m bench.sim_loop
	$(UV) run --frozen python -m bench.request_cost
	$(UV) run --frozen --group bench python -m bench.api_latency --seconds 30
	$(UV) run --frozen python -m bench.estop_latency --estops 100
	$(UV) run --frozen python -m bench.live_view --seconds 130
	$(UV) run --frozen --extra ray python -m bench.population --rounds 2 --n 100

clean:  ## remove caches and the compiled loop (keeps .venv and data/)
	rm -rf .pytest_cache .mypy_cache .ruff_cache .hypothesis build

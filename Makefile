# deckland: `make sil` flies a landing in the simulator, `make test` runs the tests.
# Both set up everything they need on a fresh Debian/Ubuntu machine (Python venv, Debian packages for the tests).

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup system-deps sil sil-headless test lint typecheck bench clean

$(BIN)/deckland: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	@touch $@

setup: $(BIN)/deckland

# Debian packages the tests use for real: RTKLIB (rtkrcv) and Chromium (the web UI tests).
system-deps:
	@missing=""; \
	command -v rtkrcv >/dev/null || missing="$$missing rtklib"; \
	command -v chromium >/dev/null || missing="$$missing chromium"; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  $(SUDO) apt-get update -qq && $(SUDO) DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	fi

# The whole system with the ground station; open the printed URL. Ctrl-C stops everything.
sil: setup
	$(BIN)/deckland sil

# One scripted landing in 4 m/s wind and sea state 4; writes report.json.
sil-headless: setup
	$(BIN)/deckland sil --headless --land-after 20 --until-landed --timeout 300 --seed 1 --wind 4 --wind-dir 45 \
	  --sea-state 4 --report report.json

lint: setup
	$(BIN)/ruff check .

typecheck: setup
	$(BIN)/mypy shared

test: setup system-deps lint typecheck
	$(BIN)/pytest -ra

bench: setup
	$(BIN)/python bench/bench_latency.py
	$(BIN)/python bench/bench_services.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache

# deckland: `make sil` flies a landing in the simulator, `make test` runs the tests.
# Both set up everything they need on a fresh Debian/Ubuntu machine (Python venv, Debian packages for the tests).

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup speedups system-deps sil sil-headless test lint typecheck bench clean

$(BIN)/deckland: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	@touch $@

# setup also compiles the lockstep's cores (deckland/speedups.py) the first time, when a C compiler is present; a
# failed or skipped build leaves the pure Python (the truth; `deckland envelope` is then ~1.9x slower).
setup: $(BIN)/deckland
	@if [ ! -f deckland/_compiled/manifest.json ]; then \
	  if command -v cc >/dev/null; then \
	    echo "compiling the lockstep cores (mypyc, ~2 min; make speedups rebuilds them after edits)"; \
	    $(BIN)/python -m deckland.speedups build >.speedups.log 2>&1 && tail -n 1 .speedups.log \
	      || echo "compiled cores not built (see .speedups.log): deckland envelope runs pure Python"; \
	  else echo "no C compiler: deckland envelope runs the pure Python cores"; fi; \
	fi

# (Re)compile the lockstep's cores with mypyc (`deckland envelope` uses them only when built from the current source).
speedups: $(BIN)/deckland
	$(BIN)/python -m deckland.speedups build

# Debian packages the tests use for real: RTKLIB (rtkrcv), Chromium (the web UI tests), docker-compose (validates the
# generated docker-compose.yml; no container engine runs on CI machines).
system-deps:
	@missing=""; \
	command -v rtkrcv >/dev/null || missing="$$missing rtklib"; \
	command -v chromium >/dev/null || missing="$$missing chromium"; \
	command -v docker-compose >/dev/null || missing="$$missing docker-compose"; \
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

# mypy on the whole package (strict on the pure cores: pyproject.toml). mypy cannot follow the editable install's
# package-dir mapping (deckland.shared -> shared/, ...), so it reads the package through .typecheck/, a tree of
# symlinks laid out as installed and rebuilt from package-dir each time; errors name the repository's files.
typecheck: setup
	@rm -rf .typecheck
	@$(BIN)/python -c 'import os, tomllib; \
	  dirs = tomllib.load(open("pyproject.toml", "rb"))["tool"]["setuptools"]["package-dir"]; \
	  os.makedirs(".typecheck/deckland"); \
	  [os.symlink(os.path.abspath(os.path.join(dirs["deckland"], f)), os.path.join(".typecheck", "deckland", f)) \
	   for f in os.listdir(dirs["deckland"]) if f not in ("__pycache__", "_compiled")]; \
	  [os.symlink(os.path.abspath(d), os.path.join(".typecheck", *pkg.split("."))) \
	   for pkg, d in dirs.items() if pkg != "deckland"]'
	@MYPYPATH=.typecheck $(BIN)/mypy -p deckland > .typecheck/mypy.out; rc=$$?; \
	  sed -e 's#^\.typecheck/deckland/\(shared\|services\|groundstation\)/#\1/#' -e 's#^\.typecheck/##' .typecheck/mypy.out; \
	  exit $$rc

test: setup system-deps lint typecheck
	$(BIN)/pytest -ra

bench: setup
	$(BIN)/python bench/bench_latency.py
	$(BIN)/python bench/bench_services.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache .typecheck deckland/_compiled .speedups.log

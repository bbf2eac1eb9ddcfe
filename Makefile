# Two commands do all set-up on a fresh machine (Python 3.11 + pip): `make demo`, `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test install clean compose-test safety-test

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[all,test]'  # every extra: the demo and the suite need them all
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/skyservo demo --out out/demo

test: $(STAMP)
	$(VENV)/bin/lint-imports
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy common services
	$(PY) -m pytest -q tests/unit
	$(PY) -m pytest -q --durations=30 tests/integration
	$(PY) -m pytest -q tests/tools

# never in a wall: real-time flights beside a CPU load (kept out of `make test`, which has 20 minutes)
safety-test: $(STAMP)
	$(PY) -m pytest -q tests/safety

clean:
	rm -rf out .pytest_cache

# the compose stack end to end with Docker Compose v2 or the best fallback (host preparation only where needed)
compose-test: $(STAMP)
	PYTHON=$(abspath $(PY)) bash deploy/compose/compose_test.sh

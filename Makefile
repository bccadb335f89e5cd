# Two set-up commands: `make run` and `make test`; each creates .venv from the lock on first use.
VENV       := .venv
PY         := $(VENV)/bin/python
LOCK       := requirements.lock
STAMP      := $(VENV)/.installed-stamp
LOCK_TOOLS := .lock-tools
ARGS       ?=
# pytest-xdist workers: one per core. Each test file stays on one worker, so its module fixtures
# (a trained runner, a certify run) are built once.
WORKERS    ?= auto
PYTEST     := TI_SKIP_VERSION_CHECK=ON $(PY) -m pytest -q -n $(WORKERS) --dist loadfile

.PHONY: run test test-slow lint lock clean

# The lock is the whole environment: exact versions with hashes, torch as its CPU build (2.13.0+cpu),
# so nothing is resolved here (--no-deps) and a second clone gets the same `pip freeze`. The project
# itself is then installed editable without build isolation, on the lock's setuptools.
$(STAMP): $(LOCK) pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --require-hashes --no-deps -r $(LOCK)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m pip check
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/ap certify --runs 500 --force $(ARGS)

test: $(STAMP)
	$(PYTEST) $(ARGS)

test-slow: $(STAMP)
	$(PYTEST) -m slow $(ARGS)

# Static checks: ruff (lint and format), the layering contracts (import-linter, pyproject.toml) and
# mypy on the safety-critical drive and bus path.
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports
	$(VENV)/bin/mypy

# Regenerate the lock from pyproject.toml's ranges (runtime, [test] and [lint] dependencies). Existing pins
# are kept where they still satisfy the ranges; `make lock ARGS=--upgrade` moves everything forward.
lock:
	test -x $(LOCK_TOOLS)/bin/pip-compile || { python3 -m venv $(LOCK_TOOLS) && \
	  $(LOCK_TOOLS)/bin/pip install --quiet 'pip==26.3.1' 'pip-tools==7.6.2'; }
	CUSTOM_COMPILE_COMMAND="make lock" $(LOCK_TOOLS)/bin/pip-compile --quiet --generate-hashes \
	  --allow-unsafe --strip-extras --extra test --extra lint --no-emit-index-url --no-emit-find-links \
	  --output-file $(LOCK) $(ARGS) pyproject.toml

clean:
	rm -rf $(VENV) $(LOCK_TOOLS) build *.egg-info

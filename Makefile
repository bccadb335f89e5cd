# Two set-up commands: `make run` and `make test`; each creates .venv on first use.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
ARGS   ?=

.PHONY: run test test-slow bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	# The CPU torch wheel first, pinned: a later unpinned resolve would pull a CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/ap certify --runs 500 --force $(ARGS)

test: $(STAMP)
	TI_SKIP_VERSION_CHECK=ON $(PY) -m pytest -q $(ARGS)

test-slow: $(STAMP)
	TI_SKIP_VERSION_CHECK=ON $(PY) -m pytest -q -m slow $(ARGS)

clean:
	rm -rf $(VENV) build *.egg-info

# One entry point. Both main targets create the virtual environment and install the project
# themselves, so a fresh machine with Python 3.11, pip and venv needs nothing else.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
GSQ    := $(VENV)/bin/gsq
STAMP  := $(VENV)/.installed
OUT    ?= out
DEMO_ARGS ?=

.PHONY: demo test test-unit test-integration bench design install clean

# setup.py and the C sources: the C step backend is compiled at install time (docs/backend.md)
$(STAMP): pyproject.toml setup.py gs_cstep/_build.py gs_cstep/c/gs_step.c gs_cstep/c/gs_step.h
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

## the main job: the thesis' Lissajous flight (see README)
demo: $(STAMP)
	mkdir -p $(OUT)
	$(GSQ) demo --out $(OUT) $(DEMO_ARGS)

## every test; CI runs this. The timing-sensitive (serial) tests run one at a time while the
## offline computations run beside them at the lowest CPU priority (nice 19: they take only the
## core the serial tests leave idle); then the rest on two workers. The offline log is printed
## when they end.
test: $(STAMP)
	mkdir -p $(OUT); \
	nice -n 19 $(PY) -m pytest -m "offline and not serial" -p no:cacheprovider --durations=10 \
		> $(OUT)/test-offline.log 2>&1 & o=$$!; \
	trap 'kill $$o 2>/dev/null' INT TERM; \
	$(PY) -m pytest -m serial --durations=15; a=$$?; \
	wait $$o; c=$$?; echo "--- offline tests (nice 19, beside the serial ones) ---"; \
	cat $(OUT)/test-offline.log; \
	$(PY) -m pytest -m "not serial and not offline" -n 2 --dist loadgroup --durations=15; b=$$?; \
	test $$a -eq 0 -a $$b -eq 0 -a $$c -eq 0

test-unit: $(STAMP)
	$(PY) -m pytest -m "not integration"

test-integration: $(STAMP)
	$(PY) -m pytest -m integration

bench: $(STAMP)
	$(GSQ) bench

design: $(STAMP)
	mkdir -p $(OUT)
	$(GSQ) design --out $(OUT)/table.npz

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .hypothesis

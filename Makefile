# One-command setup: every target creates .venv and installs pinned deps if needed.
PY      ?= python3.11
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
export QT_QPA_PLATFORM ?= offscreen
export SDL_VIDEODRIVER ?= dummy
export SDL_AUDIODRIVER ?= dummy
# Everything ruff checks: the packages, the entry point, the tests, the speed measurements
# (benchmarks/perf/), the experiment drivers and analysis (experiments/) and the repository's own
# scripts (make_results.py).
LINT_PATHS := agsa app main.py tests benchmarks experiments scripts
# Test processes (pytest-xdist): one per core of the 2-core lab and CI machines. TEST_WORKERS=0 runs serially.
TEST_WORKERS ?= 2

.PHONY: run test test-fast lint demo screenshots bench results clean sysdeps

$(STAMP): requirements.txt
	@$(MAKE) --no-print-directory sysdeps
	@test -x $(VPY) || $(PY) -m venv $(VENV) || python3 -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -r requirements.txt
	@bash scripts/sysdeps.sh --python $(VPY)
	@touch $(STAMP)

# System libraries Qt's platforms (offscreen, xcb, wayland; derived with ldd once PySide6 is
# installed) and SDL need, and Xvfb for the real-display test; installed only when missing (Debian).
sysdeps:
	@bash scripts/sysdeps.sh $(if $(wildcard $(VPY)),--python $(VPY)) --test

run: $(STAMP)
	@bash scripts/sysdeps.sh --python $(VPY)
	@if [ -n "$$DISPLAY$$WAYLAND_DISPLAY" ]; then \
		env -u QT_QPA_PLATFORM $(VPY) main.py app; \
	else \
		echo "No display found: running the headless demo instead (python main.py demo)."; \
		$(VPY) main.py demo; \
	fi

demo: $(STAMP)
	$(VPY) main.py demo

test: $(STAMP)
	@bash scripts/sysdeps.sh --python $(VPY) --test
	$(VPY) -m ruff check $(LINT_PATHS)
	$(VENV)/bin/lint-imports
	$(VPY) -m pytest -n $(TEST_WORKERS)

test-fast: $(STAMP)
	@bash scripts/sysdeps.sh --python $(VPY) --test
	$(VPY) -m pytest -n $(TEST_WORKERS) -m "not slow"

lint: $(STAMP)
	$(VPY) -m ruff check $(LINT_PATHS)
	$(VENV)/bin/lint-imports

# RESULTS.md from every docs/results/NAME/table.csv with a headline.toml (scripts/make_results.py);
# tests/scripts/test_make_results.py fails when the committed page is not what the tables give.
results: $(STAMP)
	PYTHONPATH=. $(VPY) scripts/make_results.py

screenshots: $(STAMP)
	$(VPY) main.py screenshots --out out/screenshots

clean:
	rm -rf $(VENV) .pytest_cache

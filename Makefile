# SimView: two entry points, `make demo` and `make test`. Both create .venv if missing.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO_OUT ?= demo_out

.PHONY: demo test test-fast lint bench install clean browser assets

$(BIN)/python:
	@command -v $(PY) >/dev/null 2>&1 || { echo "error: $(PY) not found (SimView needs Python 3.11)"; exit 1; }
	$(PY) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml requirements.lock
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -r requirements.lock
	$(BIN)/python -m pip install -q --no-deps -e .
	@touch $(STAMP)

install: $(STAMP)

# The page test drives a real headless Chromium (Debian's chromium + chromium-driver). Installed
# here when missing and running as root (CI); otherwise the test says what to run and skips.
browser:
	@if [ ! -x /usr/bin/chromium ] || [ ! -x /usr/bin/chromedriver ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null) \
	      || echo "note: could not install chromium + chromium-driver; the browser test will skip"; \
	  else \
	    echo "note: chromium missing; as root: apt-get install chromium chromium-driver (the browser test skips)"; \
	  fi; \
	fi

# The Sweet Home 3D furniture libraries (Debian's sweethome3d-furniture, fetched with apt-get
# download, no root needed) into ~/.cache/simview/assets; as root, the package lists are
# refreshed first when the download finds none.
assets: $(STAMP)
	@$(BIN)/simview assets list >/dev/null 2>&1 || $(BIN)/simview assets fetch \
	  || { [ "$$(id -u)" = 0 ] && apt-get update -qq && $(BIN)/simview assets fetch; } \
	  || echo "note: no furniture library; homes get procedural furniture (see docs/assets.md)"

demo: $(STAMP) assets
	$(BIN)/simview demo --out $(DEMO_OUT)

test: $(STAMP) browser assets
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff format --check simview tests bench
	$(BIN)/ruff check simview tests bench
	$(BIN)/mypy simview

bench: $(STAMP)
	$(BIN)/python bench/render.py
	$(BIN)/python bench/explore.py
	$(BIN)/python bench/embed.py
	$(BIN)/python bench/retrieve.py
	$(BIN)/python bench/finetune.py

clean:
	rm -rf $(VENV) $(DEMO_OUT) .pytest_cache .mypy_cache .ruff_cache

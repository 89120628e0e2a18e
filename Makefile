# The README's two set-up commands. Both create .venv when it is absent and
# install the project into it, so a fresh machine needs only python3.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test lint sim screenshot accuracy-plot icons desktop clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/gripsight

test: $(STAMP)
	QT_QPA_PLATFORM=offscreen $(BIN)/python -m pytest -q
	$(BIN)/lint-imports
	$(BIN)/ruff check app widgets services tests benchmarks

lint: $(STAMP)
	$(BIN)/lint-imports
	$(BIN)/ruff check app widgets services tests benchmarks

sim: $(STAMP)
	$(BIN)/gripsight sim

screenshot: $(STAMP)
	xvfb-run -a -s "-screen 0 1440x900x24" $(BIN)/gripsight screenshot --frames 60 \
	    --width 1100 --palette --out docs/console.png

accuracy-plot: $(STAMP)
	$(BIN)/gripsight accuracy --plot docs/accuracy.png

icons: $(STAMP)
	QT_QPA_PLATFORM=offscreen $(BIN)/python -m widgets.icons assets

# the desktop's application menu entry and icon, for the user who runs make
DESKTOP_DIR := $(HOME)/.local/share
desktop:
	install -Dm644 assets/gripsight.desktop $(DESKTOP_DIR)/applications/gripsight.desktop
	install -Dm644 assets/gripsight.svg $(DESKTOP_DIR)/icons/hicolor/scalable/apps/gripsight.svg
	for n in 16 24 32 48 64 128 256; do install -Dm644 assets/icons/hicolor/$${n}x$${n}/apps/gripsight.png \
	    $(DESKTOP_DIR)/icons/hicolor/$${n}x$${n}/apps/gripsight.png; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache

# Two entry points for a fresh machine: `make demo` and `make test`.
# Both create or refresh the project's own virtual environment in .venv.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test venv clean bench

# The stamp depends on the packaging files, so a changed dependency list (or the
# interpreter-start hook of setup.py, packaging/*.pth) re-installs.
$(STAMP): pyproject.toml setup.py packaging/mitsuba_btf_llvm.pth
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/mlvq demo -o results/

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python bench/compress.py
	$(BIN)/python bench/decode.py

clean:
	rm -rf $(VENV) results .cache

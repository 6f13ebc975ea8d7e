# The two set-up commands of the README are `make run` and `make test`; both create the
# virtual environment and install the project into it on first use.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: run test bench bench-soak lint generate clean firmware-c

$(STAMP): pyproject.toml
	@test -x $(PY) || { echo "make: creating the virtual environment $(VENV)/"; \
		$(PYTHON) -m venv $(VENV); }
	@echo "make: installing the project and its test tools into $(VENV)/ (pip, once; a minute or two the first time)"
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	@echo "make: $(VENV)/ is ready"
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/aecom run

# the suite on PYTEST_WORKERS pytest-xdist workers, one test file per worker at a time (a file's
# module fixtures are run once; tests/hil stays on one worker, also with a real board);
# `make test PYTEST_WORKERS=0` runs it in one process. More than 2 workers on 2 cores overload
# the real-time tests (telemetry-rate, wall-clock loops)
PYTEST_WORKERS ?= 2
test: $(STAMP)
	$(PY) -m protocol.generate --check
	$(PY) -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile

bench: $(STAMP)
	@for script in bench/bench_*.py; do echo; $(PY) $$script || exit 1; done
	@echo; $(VENV)/bin/aecom campaign --out out/campaign

bench-soak: $(STAMP)
	$(PY) bench/bench_safety.py --soak

# ruff, mypy, the rooms of ARCHITECTURE.md (import-linter contracts in pyproject.toml), the
# module-size rule and the firmware's integer-only rules (tools/)
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports
	$(PY) -m tools.check_module_size
	$(PY) -m tools.check_firmware_rules firmware_py

# the C firmware's ELFs for qemu's netduinoplus2 and the STM32F4DISCOVERY (arm-none-eabi-gcc,
# libnewlib-arm-none-eabi); `make -C firmware_c/port/stm32f4discovery flash` writes the board
firmware-c:
	$(MAKE) -C firmware_c/port/qemu_netduinoplus2
	$(MAKE) -C firmware_c/port/stm32f4discovery

generate: $(STAMP)
	$(PY) -m protocol.generate

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache .hypothesis .import_linter_cache out

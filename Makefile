# fetchcarry: `make demo` and `make test` are the two commands a newcomer needs.
# Every target first makes sure the venv exists with the pinned packages (a no-op when up to date) and
# that a Vulkan device exists (software lavapipe set up under .vendor/ only where none is found). Set-up,
# not the tests, also installs Debian's chromium for the browser test where it is missing and this is root
# (scripts/setup-browser.sh prints what apt-get installs; elsewhere that one test skips, saying why).

PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
VK_ICD := .vendor/vulkan/lvp_icd.json

# The project's own Ray and Vulkan settings; the code sets the Ray ones too (orchestrator/cluster.py).
export RAY_USAGE_STATS_ENABLED := 0
export RAY_USAGE_STATS_REPORT_URL := http://127.0.0.1:9/
export HF_HUB_OFFLINE := 1
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: setup demo test bench lint clean vulkan browser

setup: $(STAMP) vulkan browser

$(STAMP): pyproject.toml requirements.lock
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade "pip>=24"
	$(PY) -m pip install -q -c requirements.lock -e ".[dev]"
	touch $(STAMP)

vulkan: $(STAMP)
	@bash scripts/setup-vulkan.sh

browser:
	@bash scripts/setup-browser.sh

demo: setup
	$(PY) -m orchestrator.demo

test: setup
	$(VENV)/bin/pytest -q

bench: setup
	$(PY) -m bench

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf runs artifacts .pytest_cache

# Two commands for a newcomer: `make demo` (the main job) and `make test` (the test suite).
# Both first make a local venv once (.venv) and install the project into it, pinned to the versions
# the tests last passed with (constraints.txt; `CONSTRAINTS=` installs without them); `make test`
# also installs Debian's chromium for the browser tests of the live view.
VENV        := .venv
BIN         := $(VENV)/bin
STAMP       := $(VENV)/.installed-stamp
PYTHON      ?= python3
CONSTRAINTS ?= constraints.txt
NEXT        := .venv-next
CHROMIUM    := /usr/bin/chromium
SUDO        := $(if $(filter 0,$(shell id -u)),,sudo)
TEST_WORKERS ?= 4

MDI_NPM     := @mdi/svg@7.4.47
FONT        := /usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf

.PHONY: demo test setup clean constraints train-data

setup: $(STAMP)

$(STAMP): pyproject.toml $(CONSTRAINTS)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check $(if $(CONSTRAINTS),-c $(CONSTRAINTS)) -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/clipswarm-gcs fly "a diamond" --fleet sitl/fleet-fake.yaml

# The suite on TEST_WORKERS processes (pytest-xdist): the flights mostly wait on real time, so more
# workers than cores pay. The tests of one shared flight stay on one worker (xdist_group, loadgroup);
# each worker takes UDP ports from a block of its own. The slowest tests are listed at the end.
test: $(STAMP) $(CHROMIUM) $(FONT)
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup --durations=15

# The bundled scorer's training sources (scripts/train_shape_clip.py): the `train` extra, Material Design's
# aliases and tags (npm, into .train/), DejaVu Sans Bold for letters and digits (Debian).
train-data: $(STAMP) $(FONT)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check $(if $(CONSTRAINTS),-c $(CONSTRAINTS)) -e '.[train]'
	npm install --silent --no-audit --no-fund --prefix .train/npm $(MDI_NPM)

$(FONT):
	$(SUDO) apt-get install -y -q fonts-dejavu-core || { $(SUDO) apt-get update -q && $(SUDO) apt-get install -y -q fonts-dejavu-core; }

# The view's browser tests drive Debian's Chromium, headless (apt, once per machine).
$(CHROMIUM):
	$(SUDO) apt-get install -y -q chromium || { $(SUDO) apt-get update -q && $(SUDO) apt-get install -y -q chromium; }

# Maintainers: move constraints.txt forward to the newest releases pyproject.toml allows. They are
# installed in a fresh venv and written only once the whole test suite passes on them.
constraints:
	rm -rf $(NEXT)
	$(MAKE) test VENV=$(NEXT) CONSTRAINTS=
	{ echo '# The exact versions `make test` last passed with; make setup, test and demo install against them.'; \
	  echo "# Made by \`make constraints\` (see the README) on $$($(NEXT)/bin/python -c \
	    'import platform as p; print("Python", p.python_version(), p.system(), p.machine())')."; \
	  $(NEXT)/bin/python -m pip freeze --exclude-editable; } > constraints.txt
	rm -rf $(NEXT)

clean:
	rm -rf $(VENV) $(NEXT) runs plans

# granflow_fem: every set-up step lives here, so that a fresh machine, CI and the Dockerfile run
# the same commands.  `make demo` runs the main demo, `make test` the test suite, `make verify`
# the slow verifications it leaves out (tests marked `verify`); each creates (or reuses) the
# virtual environment .venv first, with the exact versions of constraints.txt.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv demo test verify demos bench bench-sweep docker-check constraints clean

# the package's bytecode too, as pip writes it for the packages it installs (an editable
# install has none): where PYTHONDONTWRITEBYTECODE is set, every granflow process (hundreds in
# the tests) would otherwise compile the package again, 0.1 s of CPU each
venv: $(STAMP)
	@$(BIN)/python -m compileall -q granflow_fem

$(STAMP): pyproject.toml constraints.txt
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else "granflow_fem needs Python >= 3.12 (found " + sys.version.split()[0] + "); with pyenv, .python-version selects 3.12")'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -c constraints.txt --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt dolfinx-solver-real
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[test,viz]"
	touch $(STAMP)

demo: venv
	$(BIN)/python demos/fig7_hysteresis.py

demos: venv
	for d in demos/*.py; do $(BIN)/python $$d || exit 1; done

test: venv
	$(BIN)/python -m pytest

# the tests marked `verify` (pyproject.toml), spread test by test over the cores: the demos
# are one file
verify: venv
	$(BIN)/python -m pytest -m verify --dist load

# work-precision benchmarks against the exact model, the collocation peer and AUTO-07p (issues
# 5, 9, 12), the atlas against AUTO-07p's two-parameter continuation (issue 23) and the friction
# laws' limit eps -> 0: regenerates benchmarks/REPORT.md, results.json,
# auto07p/two_parameter.json, FRICTION.md, friction.json and *.png, then the numbers that
# README.md and docs/performance.md quote from them (benchmarks/docs_numbers.py; about 25
# minutes).  AUTO-07p and gfortran come from apt-get when missing; where that is not possible
# the AUTO-07p parts are skipped with a one-line message (the two-parameter section of REPORT.md
# then keeps the numbers of its last run).  Then the OpenFOAM closure probe: probe.py reruns
# OpenFOAM's closures into benchmarks/openfoam/reference.json (exit 3 with one line where
# OpenFOAM is not installed: skipped, the stored reference is kept) and compare.py writes the
# menu's comparison into REPORT.md and its mdot* table into docs/closures.md (about 1 minute).
AUTO_DIR ?= /usr/lib/auto-07p
bench: venv
	@if ! command -v gfortran >/dev/null 2>&1 || ! ls $(AUTO_DIR)/lib/*.o >/dev/null 2>&1; then \
	  (apt-get update -qq && apt-get install -y -qq auto-07p gfortran) >/dev/null 2>&1 \
	  || echo "make bench: could not apt-get install auto-07p gfortran; the AUTO-07p part is skipped"; \
	fi
	AUTO_DIR=$(AUTO_DIR) $(BIN)/python benchmarks/work_precision.py
	AUTO_DIR=$(AUTO_DIR) $(BIN)/python benchmarks/auto07p/compare.py || [ $$? -eq 3 ]
	$(BIN)/python benchmarks/friction_limit.py
	$(BIN)/python benchmarks/openfoam/probe.py || [ $$? -eq 3 ]
	$(BIN)/python benchmarks/openfoam/compare.py
	$(BIN)/python benchmarks/closure_peer.py
	$(BIN)/python benchmarks/docs_numbers.py

# the atlas sweep's speed-up on 2 MPI ranks against 1 in the same run (issue 13):
# benchmarks/SWEEP.md and benchmarks/sweep.json, and the README's numbers from it (about 6 minutes)
bench-sweep: venv
	$(BIN)/python benchmarks/sweep_scaling.py
	$(BIN)/python benchmarks/docs_numbers.py

# build the Docker image and run the main demo and the tests in it, as a user would; where no
# Docker daemon answers (this project's machines), say so in one line and succeed
docker-check:
	@if ! docker info >/dev/null 2>&1; then \
	  echo "make docker-check: no Docker daemon answers here; skipped"; \
	else \
	  docker build -t granflow . \
	  && mkdir -p out && docker run --rm --user "$$(id -u):$$(id -g)" -v "$$PWD/out:/app/out" granflow \
	  && docker run --rm granflow make test; \
	fi

# pin what the working .venv has (every package but this one) for make venv and the Dockerfile
constraints: venv
	{ sed -n '1,2p' constraints.txt; $(BIN)/python -m pip freeze --all --exclude-editable; } > constraints.new
	mv constraints.new constraints.txt

clean:
	rm -rf $(VENV) out .pytest_cache

# multiscale: `make demo` runs the default scene end to end, `make test` the test suites.
PY ?= /usr/bin/python3
MPIRUN ?= mpirun
NP ?= 2
# OpenMPI refuses root unless told otherwise (CI and containers run as root)
export OMPI_ALLOW_RUN_AS_ROOT = 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM = 1
# quiet OpenMPI's warnings about absent network fabrics on single machines
export OMPI_MCA_btl_base_warn_component_unused = 0
export PYTHONDONTWRITEBYTECODE = 1
PYTEST = $(PY) -m pytest -p no:cacheprovider

.PHONY: install demo test test-serial test-mpi check-install validate bench clean

install:
	@bash scripts/install.sh

# one MPI job: LIGGGHTS in-process on both ranks, then the LBM cells spread over them
demo: install
	NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 $(MPIRUN) -n $(NP) $(PY) -m multiscale run scenes/demo.toml --out runs/demo

test: install
	$(MAKE) --no-print-directory test-serial
	$(MAKE) --no-print-directory test-mpi

# pytest's exit 5 means it collected no test: a selection that matches nothing fails, and says so
NO_TESTS = { rc=$$?; [ $$rc -ne 5 ] || echo "make $@: pytest collected no tests (exit 5)" >&2; exit $$rc; }

# two pytest-xdist workers fill the two cores (the tests reading the session's tiny DEM share one
# worker: tests/conftest.py): 3 min 39-46 s in .ci/run at d72e0fe on this 2-core machine, 7 min 51 s
# in a very slow hour at 7430b34 (README, "Set-up")
test-serial:
	$(PYTEST) -n $(NP) --dist loadgroup -m "not mpi and not slow" tests || $(NO_TESTS)

# one numba thread per rank: two ranks already fill the two cores
test-mpi:
	NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 $(MPIRUN) -n $(NP) $(PY) -m pytest -p no:cacheprovider --color=no --with-mpi -m "mpi and not slow" -q tests || $(NO_TESTS)

# a regular (non-editable) install into a scratch venv runs tiny's DEM from another folder (.ci/run runs it)
check-install: install
	bash scripts/check_install.sh

validate: install
	$(PY) -m multiscale validate

bench: install
	for b in benchmarks/bench_*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf runs benchmarks/results .pytest_cache build *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

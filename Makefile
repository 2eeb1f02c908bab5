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

.PHONY: install demo test test-serial test-mpi validate bench clean

install:
	@bash scripts/install.sh

demo: install
	$(PY) -m multiscale run scenes/demo.toml --out runs/demo

test: install
	$(MAKE) --no-print-directory test-serial
	$(MAKE) --no-print-directory test-mpi

test-serial:
	$(PYTEST) -m "not mpi and not slow" tests

# one numba thread per rank: two ranks already fill the two cores
test-mpi:
	NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 $(MPIRUN) -n $(NP) $(PY) -m pytest -p no:cacheprovider --color=no -m "mpi and not slow" -q tests

validate: install
	$(PY) -m multiscale validate

bench: install
	for b in benchmarks/bench_*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf runs benchmarks/results .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

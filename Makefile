# One obvious way to run each thing. `make run` and `make test` are all a new user types:
# both install what is missing first (Debian's Open MPI, then a venv at .venv).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The optional viewers (MDAnalysis, imageio-ffmpeg, pandas, xarray, h5netcdf): the tests prove
# the files open in them, so `make test` installs them; `make run` stays light without them.
VIEW_STAMP := $(VENV)/.installed-view
# The optional FMM (fmm3dpy, extra "fast"; a 5.4 MB binary wheel: 6.6 s download + 1.4 s
# install, measured here): the tests check it against direct sums, so `make test` installs it;
# without it every product is summed directly.
FAST_STAMP := $(VENV)/.installed-fast
# The optional NUFFT (finufft, extra "periodic") of the periodic-box product: the tests check it
# against a plain Ewald sum, so `make test` installs it; without it those tests are skipped.
PERIODIC_STAMP := $(VENV)/.installed-periodic
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

# Open MPI refuses root without both variables; more ranks than cores need oversubscription.
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1
# Numba's threading layer is not used; keep BLAS to one thread per rank so ranks do not fight.
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: install mpi run test test-slurm stability convergence bench bench-runner paper paper-largeB clean

install: mpi $(STAMP)

mpi:
	@if ! command -v mpirun >/dev/null 2>&1 || ! dpkg -s libopenmpi-dev >/dev/null 2>&1; then \
	  echo "make: installing Open MPI from Debian (openmpi-bin libopenmpi-dev)"; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq openmpi-bin libopenmpi-dev; \
	fi

$(STAMP): pyproject.toml
	@[ -x $(PY) ] || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@echo "make: compiling the numba kernels once (cached for every later run)"
	$(PY) -m filsed_mpi simulate --scene III --d 0.5 --t-end 0.02 > /dev/null
	$(PY) -m filsed_mpi simulate --scene III --d 0.5 --t-end 2e-5 --integrator inertial > /dev/null
	$(PY) -m filsed_mpi simulate --scene single --N 5 --B 10 --kT 0.5 --mobility rpy --t-end 1e-4 > /dev/null
	@touch $(STAMP)

run: install
	mpirun -q -n 2 $(PY) -m filsed_mpi default

$(VIEW_STAMP): $(STAMP)
	$(PY) -m pip install -q -e '.[test,view]'
	@touch $(VIEW_STAMP)

$(FAST_STAMP): $(STAMP)
	@$(PY) -m pip install -q -e '.[test,fast]' && touch $(FAST_STAMP) || \
	  echo "make: the optional fmm3dpy did not install; the FMM tests are skipped"

$(PERIODIC_STAMP): $(STAMP)
	@$(PY) -m pip install -q -e '.[test,periodic]' && touch $(PERIODIC_STAMP) || \
	  echo "make: the optional finufft did not install; the periodic product tests are skipped"

# two pytest-xdist workers, each test file whole on one worker (its fixtures and order kept)
test: install $(VIEW_STAMP) $(FAST_STAMP) $(PERIODIC_STAMP)
	$(PY) -m pytest -q -m "not slurm" -n 2 --dist loadfile --durations=25

# The Slurm job scripts under a real one-node Slurm set up on this machine (as root, Debian:
# jobs/slurm-setup.sh installs and starts it), preempted and requeued: a few minutes.
test-slurm: install
	$(SUDO) jobs/slurm-setup.sh
	$(PY) -m pytest -q -rP -m slurm tests/test_slurm.py

stability: install
	$(PY) -m filsed_mpi stability --out stability/stability.csv

bench: install
	$(PY) -m filsed_mpi bench --out bench/bench.json

# the work-precision figures of docs/numerics.md (scene III, d = L, B = 1 and 200)
convergence: install
	$(PY) -m filsed_mpi convergence --scene III --B 1 --d 1 --t-end 5 --out convergence
	$(PY) -m filsed_mpi convergence --scene III --B 200 --d 1 --t-end 5 --out convergence --solvers auto dense-reuse

# Parallel efficiency 1 vs 2 ranks and checkpoint overhead (jobs/BENCHMARKS.md), a few minutes.
bench-runner: install
	$(PY) -m filsed_mpi bench --mode runner

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
	find . -name __pycache__ -prune -exec rm -rf {} +

# Every figure of the paper (docs/paper.md): the sweep, B*(d) by bisection in
# rounds seeded by the sweep, the tilted filaments, the seeded perturbation ensembles (nested
# sweeps), then gather (report.md, exponents.csv, phase_diagram.csv, ensembles.csv, figures/);
# then the large-B regime into its own tree (below). About 9 min on 2 cores, measured.
paper: install
	mpirun -q -n 2 $(PY) -m filsed_mpi run jobs/paper.toml --out paper
	mpirun -q -n 2 $(PY) -m filsed_mpi threshold --d 0.2 0.5 1 2 --seed paper --tol 0.02 --out paper/threshold
	mpirun -q -n 2 $(PY) -m filsed_mpi run jobs/paper_tilt.toml --out paper/tilt
	mpirun -q -n 2 $(PY) -m filsed_mpi run jobs/paper_ensembles.toml --out paper/ensembles/main
	mpirun -q -n 2 $(PY) -m filsed_mpi run jobs/paper_ensembles_1e5.toml --out paper/ensembles/B1e5
	$(PY) -m filsed_mpi gather paper
	$(MAKE) --no-print-directory paper-largeB

# The large-B regime of scene III (docs/paper.md, "Large B"): RPY, repel, d = 0.2 and 1,
# B = 100 .. 1e5, 20 tau_c (about 3 min on 2 shared cores). Its own tree: its RPY runs must not
# enter the Oseen phase diagram and B*(d) of ./paper/ (phase_points groups by d only).
paper-largeB: install
	mpirun -q -n 2 $(PY) -m filsed_mpi run jobs/paper_largeB.toml --out paper-largeB
	$(PY) -m filsed_mpi gather paper-largeB

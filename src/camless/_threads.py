"""One thread for the BLAS under Ipopt's linear solver, unless the user has chosen.

casadi's Ipopt runs MUMPS, whose dense kernels call the OpenBLAS casadi bundles; that library
starts a pool of one thread per core, sized from OPENBLAS_NUM_THREADS or OMP_NUM_THREADS when
it is loaded (at the first Ipopt solver). On our KKT systems the extra threads spin more than
they compute, above all where two processes share the two cores: with one thread the
benchmark's cold solves at 3000 / 6000 rpm take 0.73 / 0.69 s against 1.05 / 1.12 s, and its
13-speed robust sweep (K = 2, without the landing corrections) 62 s against 275 s
(docs/optimisation.md, "Solving"). The thread count
also changes the rounding of the factorisations and with it Ipopt's path, so that a robust
design would depend on the number of cores of the machine it ran on. This module is imported
first by ``camless/__init__.py`` and sets the variable only where the environment names no
count.
"""

from __future__ import annotations

import os

BLAS_THREADS_VAR = "OMP_NUM_THREADS"
BLAS_THREADS = "1"

os.environ.setdefault(BLAS_THREADS_VAR, BLAS_THREADS)

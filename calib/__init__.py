"""calib: calibration and design of experiments for LIGGGHTS powder models."""

import os

__version__ = "0.1.0"

# One BLAS/OpenMP thread unless the user asked for more.  calib's own numerics are small matrices
# (Gaussian processes on a few dozen runs), which a second thread does not speed up, and they run
# beside LIGGGHTS runs that use every core: there OpenBLAS's threads wait for a core by spinning,
# three times the CPU for the same work.  Effective only when calib is imported before numpy loads
# its BLAS, as the command line does.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
del _var

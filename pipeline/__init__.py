"""slipstudy: from test-drive videos and wheel logs to a validated dynamics model with wheel slip."""
import os

#: BLAS threads per process (OpenBLAS, bundled with numpy and scipy), unless the environment sets
#: them: the workflow runs one job per core, and OpenBLAS's extra threads spin-wait for work on a
#: busy machine. At the default (a thread per core) scipy's SVD of the slip fit's 2900 x 25
#: Jacobian (least_squares, trf) took 0.2-0.3 s instead of 2 ms: 4.5 of the lab floor's 14.7 s
#: joint fit. Set before numpy loads OpenBLAS (a ``python -m pipeline...`` process imports this
#: package first).
BLAS_THREADS = "1"
os.environ.setdefault("OPENBLAS_NUM_THREADS", BLAS_THREADS)

"""One BLAS thread per process: called once where a process starts (CLI, window, batch worker).

``W @ controls`` is (N, n) x (n, 3): memory bound, and multithreaded OpenBLAS spins so badly on a
busy 2-core machine that one thread was 14x faster there (7 ms against 100 ms at 100k x 28). The
weights solver is numba, not BLAS.
"""

from __future__ import annotations

import logging
import os

log = logging.getLogger(__name__)

#: BLAS threads for the session's matrix products.
BLAS_THREADS = 1
#: Environment variables through which a user chooses the BLAS threads (then we leave them).
BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

_blas_limiter = None


def limit_blas_threads() -> None:
    """Run BLAS single-threaded in this process (once), unless the user set a thread count."""
    global _blas_limiter
    if _blas_limiter is not None or any(os.environ.get(k) for k in BLAS_ENV):
        return
    try:
        from threadpoolctl import threadpool_limits

        _blas_limiter = threadpool_limits(limits=BLAS_THREADS, user_api="blas")
    except Exception as exc:  # an exotic BLAS must not stop the program, only slow it
        log.info("BLAS threads not limited: %s", exc)
        _blas_limiter = False

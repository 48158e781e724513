"""One BLAS thread while a simulation runs.

The controller's matrices are small (the mass matrix is nv x nv, nv = 35 for the default
character), so BLAS threads never pay off, and they cost: an OpenBLAS worker woken by a LAPACK
call (``np.linalg.solve`` in the recovery reference, for one) goes on spinning in
``sched_yield`` after it, and numpy and scipy each load their own OpenBLAS with its own workers.
On a 2-core machine those spinning workers take time from the controller: Fig. 7's stepping
frames ran 12 % slower with them (``bench/bench_stepping.py``, median 365 against 322 us).
"""

import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

from threadpoolctl import threadpool_limits

P = ParamSpec("P")
R = TypeVar("R")


def single_threaded_blas(fn: Callable[P, R]) -> Callable[P, R]:
    """Decorator: run ``fn`` with every loaded BLAS library limited to one thread; the
    caller's limits are restored when it returns (or raises)."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)

    return wrapper

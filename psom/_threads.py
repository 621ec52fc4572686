"""numpy's BLAS (and numba) held to one thread around work made of many small products."""

from __future__ import annotations

from contextlib import contextmanager

__all__ = ["one_blas_thread", "single_threaded"]

_CONTROLLER = None


def one_blas_thread():
    """A context manager in which numpy's BLAS (OpenBLAS, MKL, ...) runs on one thread.

    The vectorised PSOM search multiplies small matrices (a window's or a
    grid's basis against the weights) many times per query batch.  OpenBLAS
    threads such products anyway, and its threads then busy-wait on the cores
    between calls: on 2 cores the Local PSOM ran about 1.6x slower for it,
    and a detector running next to it lost its cores.  The previous limits
    are restored on exit.
    """
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")


@contextmanager
def single_threaded():
    """A context in which numpy's BLAS and psom's compiled (numba) search each run on one thread.

    For work of small batches beside other busy threads (a detector, a video
    decoder): the pools' threads would otherwise busy-wait on the cores the
    others need.  On 2 cores ``tools/bench_pipeline.py`` ran 66-68 pairs/s
    with numba's two threads and 72-73 with one, in the same slow spell of
    the machine.  Both limits are restored on exit.
    """
    import numba

    before = numba.get_num_threads()
    with one_blas_thread():
        numba.set_num_threads(1)
        try:
            yield
        finally:
            numba.set_num_threads(before)

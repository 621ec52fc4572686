"""numpy's BLAS held to one thread around work made of many small products."""

from __future__ import annotations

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


class single_threaded:
    """A context in which numpy's BLAS and psom's compiled (numba) search each run on one thread.

    For work of small batches beside other busy threads (a detector, a video
    decoder): the pools' threads would otherwise busy-wait on the cores the
    others need.  On 2 cores ``tools/bench_pipeline.py`` ran 66-68 pairs/s
    with numba's two threads and 72-73 with one, in the same slow spell of
    the machine.  Both limits are restored on exit.
    """

    def __enter__(self):
        self._blas = one_blas_thread()
        self._blas.__enter__()
        self._numba = None
        try:
            import numba

            self._numba = (numba, numba.get_num_threads())
            numba.set_num_threads(1)
        except Exception:  # noqa: BLE001 - no numba, or no parallel backend: nothing to limit
            self._numba = None
        return self

    def __exit__(self, *exc):
        if self._numba is not None:
            numba, n = self._numba
            numba.set_num_threads(n)
        return self._blas.__exit__(*exc)

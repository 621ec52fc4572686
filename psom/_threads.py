"""numpy's BLAS held to one thread around work made of many small products."""

from __future__ import annotations

__all__ = ["one_blas_thread"]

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

"""The Dask worker plugin of the study runner (imported only when a study runs on Dask:
importing :mod:`distributed` costs the command line's start-up otherwise)."""

from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["WarmPlugin"]


class WarmPlugin(WorkerPlugin):
    """:func:`flexkin.studies.runner.warm_worker` when a worker starts, so that every
    worker -- those of the cluster's start and those a nanny restarts after a loss --
    has the evaluator imported and its kernels loaded before its first task."""

    name = "flexkin-warm"

    def setup(self, worker):
        from .runner import warm_worker

        warm_worker()

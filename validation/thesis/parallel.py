"""Where the thesis study's runs run: in this process, in local processes, or on a cluster.

:func:`run_specs` runs the picklable run specs
(:class:`~stewart.validation.thesis.study.RunSpec`) one after the other, in ``workers``
local processes (joblib's loky), or on a Dask or Ray cluster (local or running) when one is
named; the results come back in the specs' order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from stewart.exceptions import InputError, plain
from stewart.params import PlatformParams
from stewart.validation.thesis.study import RunResult, RunSpec, run_one


def _run_worker(params: PlatformParams, spec: RunSpec) -> RunResult:
    import warnings

    warnings.filterwarnings("ignore")
    return run_one(params, spec)


def run_specs(params: PlatformParams, specs: Iterable[RunSpec], workers: int = 1,
              cluster: str | None = None, progress: Callable[[int], None] | None = None
              ) -> list[RunResult]:
    """Run the specs; in ``workers`` local processes (joblib), or on a cluster.

    Args:
        cluster: None (local), ``"dask"`` (a local Dask cluster), ``"dask://HOST:PORT"``
            or ``"tcp://HOST:PORT"`` (a running Dask scheduler), ``"ray"`` (a local Ray)
            or ``"ray://HOST:PORT"`` (a running Ray cluster).
        progress: called with 1 per finished run.
    """
    specs = list(specs)
    if not 1 <= workers <= 64:
        raise InputError(f"workers = {workers}: allowed 1..64")
    if cluster is None and workers == 1:
        results = []
        for spec in specs:
            results.append(run_one(params, spec))
            if progress:
                progress(1)
        return results
    from joblib import Parallel, delayed, parallel_config

    with _backend(cluster, workers) as (backend, n_jobs):
        with parallel_config(backend=backend, n_jobs=n_jobs):
            results = []
            for result in Parallel(return_as="generator")(
                    delayed(_run_worker)(params, spec) for spec in specs):
                results.append(result)
                if progress:
                    progress(1)
    return results


class _backend:
    """The joblib backend for a cluster name (a context manager)."""

    def __init__(self, cluster: str | None, workers: int) -> None:
        self.cluster = cluster
        self.workers = workers
        self._close: list[Callable[[], None]] = []

    def __enter__(self) -> tuple[str, int]:
        c = self.cluster
        if c is None:
            return "loky", self.workers
        if c == "dask" or c.startswith(("dask://", "tcp://")):
            try:
                from dask.distributed import Client, LocalCluster
            except ImportError:
                raise InputError("--cluster dask needs dask.distributed: pip install "
                                 "'stewart-platform[cluster]'") from None
            if c == "dask":
                local = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                     processes=True, dashboard_address=None)
                client = Client(local)
                self._close += [client.close, local.close]
            else:
                client = Client(c.replace("dask://", "tcp://"))
                self._close.append(client.close)
            return "dask", -1
        if c == "ray" or c.startswith("ray://"):
            try:
                import ray
                from ray.util.joblib import register_ray
            except ImportError:
                raise InputError("--cluster ray needs ray: pip install ray") from None
            ray.init(address=None if c == "ray" else c, ignore_reinit_error=True,
                     include_dashboard=False)
            register_ray()
            self._close.append(ray.shutdown)
            return "ray", -1
        raise InputError(f"cluster {plain(c)}: allowed 'dask', 'dask://HOST:PORT', "
                         "'tcp://HOST:PORT', 'ray' or 'ray://HOST:PORT'")

    def __exit__(self, *exc: object) -> None:
        for close in self._close:
            try:
                close()
            except Exception:  # shutting a cluster down must not mask the run's errors
                pass

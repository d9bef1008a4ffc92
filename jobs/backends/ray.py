"""Ray backend: batch tasks as Ray tasks, on a local Ray or an existing cluster.

Optional: ``pip install "ehmpp[ray]"``. Every task is a Ray task asking for one CPU, so a
cluster runs as many at once as it has CPUs; ``jobs`` caps the CPUs of a Ray started here (with
no ``address``). With ``address`` (``auto``, ``ray://head:10001``) the executor joins that
cluster; its nodes need ehmpp installed (or a ``runtime_env``, see the README) and must see the
logs and the output folder at the same paths (a shared file system).
"""

from __future__ import annotations

from concurrent.futures import Executor, Future
from typing import Any, Callable

from jobs.memory import ALLOCATOR_ENV
from planner.errors import UserError

# Workers of a Ray started here inherit the CLI's environment, allocator settings included
# (jobs.memory); workers on a cluster's nodes do not, so a cluster's tasks carry them in their
# runtime_env.
WORKER_RUNTIME_ENV: dict[str, Any] = {"env_vars": dict(ALLOCATOR_ENV)}


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise UserError("--backend", 'ray is not installed; install the extra: pip install "ehmpp[ray]"') from None
    return ray


class RayExecutor(Executor):
    """`concurrent.futures.Executor` over Ray tasks (``ObjectRef.future()`` per submit)."""

    def __init__(self, jobs: int, address: str | None = None) -> None:
        ray = self._ray = _ray()
        self._owns = not ray.is_initialized()
        if self._owns:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": True}
            if address is None:
                kwargs["num_cpus"] = jobs
            else:
                kwargs["address"] = address
                kwargs["runtime_env"] = WORKER_RUNTIME_ENV
            try:
                ray.init(**kwargs)
            except (ConnectionError, RuntimeError, ValueError) as err:
                raise UserError("--ray-address" if address else "--backend",
                                f"cannot start or reach Ray: {str(err).splitlines()[0] if str(err) else err!r}") from None
        self._remote: dict[Callable[..., Any], Any] = {}
        # a Ray the caller started may be a cluster's: each task carries the runtime_env then
        self._task_options: dict[str, Any] = {} if self._owns else {"runtime_env": WORKER_RUNTIME_ENV}
        self._refs: list[Any] = []
        # a Ray started here has ``jobs`` CPUs; a cluster joined (or a Ray the caller started)
        # runs as many one-CPU tasks at once as it has CPUs
        self.capacity = jobs if self._owns and address is None else max(
            jobs, int(ray.cluster_resources().get("CPU", jobs)))

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        """Run ``fn(*args, **kwargs)`` as a one-CPU Ray task; a `Future` of its result."""
        remote = self._remote.get(fn)
        if remote is None:
            remote = self._remote[fn] = self._ray.remote(num_cpus=1, max_retries=0, **self._task_options)(fn)
        ref = remote.remote(*args, **kwargs)
        self._refs.append(ref)
        return ref.future()

    def terminate(self) -> None:
        """Cancel every task not finished yet (force: running ones are killed) and shut down."""
        for ref in self._refs:
            try:
                self._ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - a finished task cannot be cancelled: nothing to do
                pass
        self.shutdown()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Shut down the Ray this executor started (a cluster it joined is left running)."""
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()


def executor(jobs: int, *, address: str | None = None) -> Executor:
    """A `RayExecutor`: a local Ray of ``jobs`` CPUs, or the cluster at ``address``."""
    return RayExecutor(jobs, address)

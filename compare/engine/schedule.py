"""The one scheduler of ``compare/``: tasks spread over a backend, each started once the task
whose output it reads (its prerequisite) has finished. A sweep's cells (:mod:`.backends`) and a
seeds plan's runs (:mod:`compare.seeds.pool`) both go through :func:`schedule`.

Backends: ``local`` (:func:`local_backend`: up to N threads, each waiting on child processes of
this one, all under one :class:`~compare.engine.supervise.Supervisor`, so that one process owns
every child when a stop comes) and ``ray`` (:func:`ray_backend`: one Ray task each on a cluster
or a local Ray instance; Ray is an optional extra, imported only there).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from compare.engine.supervise import KILL_GRACE_S, Supervisor
from mfg.runs.config import UserInputError

BACKENDS = ("local", "ray")
T = TypeVar("T", bound=Hashable)
R = TypeVar("R")


@dataclass(frozen=True)
class Backend(Generic[T]):
    """Where tasks run: ``start`` one (its Future), ``stop`` the running ones (nothing starts
    after), ``close`` at the end however it ends."""

    start: Callable[[T], Future]
    stop: Callable[[], None]
    close: Callable[[], None]


# A pipeline's way onto one backend: the backend, and what a finished task's future gives.
Placement = tuple["Backend[T]", Callable[[T, Future], R]]


def dispatch(name: str, tasks: Sequence[T], makers: Mapping[str, Callable[[], Placement]],
             collect: Callable[[T, R], bool], **options: Any) -> None:
    """The one place a backend is chosen by its name (one of :data:`BACKENDS`) and the tasks
    dispatched on it: ``makers[name]()`` gives the backend and how a finished task's future
    becomes its outcome (each pipeline its own: the sweep's cells, the seeds plan's runs, the
    evaluation's shards); :func:`schedule` runs them, ``collect(task, outcome)`` records each
    and says whether it succeeded; ``options`` are :func:`schedule`'s."""
    if name not in BACKENDS or set(makers) != set(BACKENDS):
        raise UserInputError(f"backend = {name!r} is not allowed: expected one of"
                             f" {', '.join(BACKENDS)}")
    where, outcome_of = makers[name]()
    schedule(tasks, where, lambda task, fut: collect(task, outcome_of(task, fut)), **options)


def schedule(tasks: Sequence[T], backend: Backend[T], collect: Callable[[T, Future], bool], *,
             prerequisite: Callable[[T], T | None] = lambda _: None,
             blocked: Callable[[T, T], None] = lambda task, pre: None,
             meanwhile: Callable[[], None] = lambda: None,
             stopping: Callable[[int], None] = lambda running: None) -> None:
    """Run every task on ``backend``; ``collect(task, future)`` (in this thread, as tasks
    finish) records one and says whether it succeeded. A task waits for its ``prerequisite``
    among ``tasks`` (one not among them counts as finished); a failed prerequisite fails it
    unrun (``blocked(task, pre)``). ``meanwhile`` runs here once the first tasks are started.
    On a stop (Ctrl-C, SIGTERM, any error) the tasks finished by then are collected,
    ``stopping(n running)`` is told, the backend stopped and the exception raised again."""
    waiting = {task: prerequisite(task) for task in tasks}
    running: dict[Future, T] = {}
    failed: set[T] = set()

    def launch_ready() -> None:
        for task, pre in list(waiting.items()):
            if pre is not None and pre in failed:
                blocked(task, pre)
                failed.add(task)
            elif pre is None or (pre not in waiting and pre not in running.values()):
                running[backend.start(task)] = task
            else:
                continue
            del waiting[task]

    def take(fut: Future) -> None:
        task = running.pop(fut)
        if not collect(task, fut):
            failed.add(task)

    try:
        launch_ready()
        meanwhile()
        while running:
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                take(fut)
            launch_ready()
    except BaseException:
        for fut in [f for f in running if f.done()]:  # finished before the stop: keep them
            take(fut)
        if running:
            stopping(len(running))
        backend.stop()
        raise
    finally:
        backend.close()


def local_backend(workers: int, work: Callable[[T, Supervisor], Any],
                  grace_s: float | None = KILL_GRACE_S, sup: Supervisor | None = None,
                  ) -> Backend[T]:
    """Up to ``workers`` tasks at a time, ``work(task, supervisor)`` each in a thread that only
    waits on the child processes it starts under the one supervisor (nothing is pickled; ``sup``
    when the caller starts processes under it too, else a new one with ``grace_s``: between
    SIGTERM and SIGKILL on a stop, None: until they exit, so that a learner finishes its
    iteration and checkpoints)."""
    sup = sup if sup is not None else Supervisor(grace_s=grace_s)
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="task")
    return Backend(start=lambda task: pool.submit(work, task, sup), stop=sup.stop,
                   close=lambda: pool.shutdown(wait=True, cancel_futures=True))


def inline_backend(work: Callable[[T], Any]) -> Backend[T]:
    """Tasks run one after another in the calling thread as they are started (each Future
    is done when ``start`` returns): nothing is pickled or started, what this process
    registered (a polling model of a test) is there, and a stop interrupts the running task at
    once. An error of a task is its Future's; a stop (Ctrl-C, SIGTERM) is raised."""
    def start(task: T) -> Future:
        fut: Future = Future()
        try:
            fut.set_result(work(task))
        except Exception as exc:
            fut.set_exception(exc)
        return fut

    return Backend(start=start, stop=lambda: None, close=lambda: None)


def init_ray(workers: int, address: str | None) -> bool:
    """Join the cluster at ``address``, or start a local Ray instance with ``workers`` CPUs,
    unless Ray is running in this process already; returns whether it was started here (and
    so is the caller's to shut down)."""
    import ray  # optional extra: only the ray backend needs it

    if ray.is_initialized():
        return False
    if address:
        ray.init(address=address)
    else:
        ray.init(num_cpus=workers, include_dashboard=False)
    return True


def ray_backend(workers: int, address: str | None, function: Callable[..., Any],
                call: Callable[[T], tuple[dict[str, float], tuple[Any, ...]]]) -> Backend[T]:
    """One Ray task per task: ``function(*args)`` with the resources ``call(task)`` gives
    (``({"num_cpus": 1}, args)``); no automatic retry (a failure is recorded, and the next
    invocation reruns it). No address: a local Ray instance with ``workers`` CPUs, shut down at
    the end; an address joins that cluster."""
    import ray  # optional extra: only this backend needs it

    started_here = init_ray(workers, address)
    remote = ray.remote(max_retries=0)(function)
    refs: dict[Future, Any] = {}

    def start(task: T) -> Future:
        resources, args = call(task)
        ref = remote.options(**resources).remote(*args)
        fut = ref.future()
        refs[fut] = ref
        return fut

    def stop() -> None:
        live = [ref for fut, ref in refs.items() if not fut.done()]
        for ref in live:
            ray.cancel(ref)  # KeyboardInterrupt inside the task, which kills its commands
        if live:
            ray.wait(live, num_returns=len(live), timeout=2 * KILL_GRACE_S)

    def close() -> None:
        if started_here:
            ray.shutdown()

    return Backend(start=start, stop=stop, close=close)


def ray_failure(exc: Exception) -> str:
    """The one line a Ray task's failure is recorded with, ``ray: FIRST LINE`` of Ray's
    message (a worker died, a node was lost); an error that is not Ray's is raised again."""
    if not ray_error(exc):
        raise exc
    text = str(exc).strip()
    return f"ray: {text.splitlines()[0] if text else type(exc).__name__}"


def ray_error(exc: BaseException) -> bool:
    """Whether ``exc`` is Ray's (a worker died, a node was lost), to be recorded as the task's
    failure rather than raised."""
    try:
        import ray
    except ImportError:
        return False
    return isinstance(exc, ray.exceptions.RayError)

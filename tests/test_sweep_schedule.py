"""The one scheduler (compare.engine.schedule): a task starts only after its prerequisite has
finished, a failed prerequisite fails its dependents unrun, the work meanwhile runs once, and a
stop collects what finished before it and stops the backend. Local backend, no processes."""

from __future__ import annotations

import threading

import pytest

from compare.engine.schedule import local_backend, schedule


def test_a_task_starts_after_its_prerequisite_and_a_failure_blocks_its_dependents():
    started: list[str] = []
    lock = threading.Lock()

    def work(task: str, sup) -> str:
        with lock:
            started.append(task)
        return "bad" if task == "b" else "ok"

    collected, blocked, meanwhile = {}, [], []
    after = {"a2": "a", "b2": "b", "c": None, "a": None, "b": None}

    def collect(task: str, fut) -> bool:
        collected[task] = fut.result()
        return fut.result() == "ok"

    schedule(["a2", "b2", "a", "b", "c"], local_backend(2, work), collect,
             prerequisite=after.get, blocked=lambda t, pre: blocked.append((t, pre)),
             meanwhile=lambda: meanwhile.append(True))
    assert collected == {"a": "ok", "b": "bad", "c": "ok", "a2": "ok"}
    assert blocked == [("b2", "b")] and "b2" not in started
    assert started.index("a2") > started.index("a")  # it read what a wrote
    assert meanwhile == [True]


def test_a_prerequisite_outside_the_tasks_counts_as_finished():
    done = []
    schedule(["x"], local_backend(1, lambda task, sup: task),
             lambda task, fut: done.append(fut.result()) or True,
             prerequisite=lambda task: "finished-earlier")
    assert done == ["x"]


def test_a_stop_keeps_what_finished_and_stops_the_backend():
    release = threading.Event()

    def work(task: str, sup) -> str:
        if task == "slow":
            release.wait(timeout=30)
        return task

    backend = local_backend(2, work)
    stopped, told, collected = [], [], []
    backend = type(backend)(start=backend.start, close=backend.close,
                            stop=lambda: (stopped.append(True), release.set()))

    def collect(task: str, fut) -> bool:
        collected.append(task)
        if task == "fast":  # a Ctrl-C while the slow one runs
            raise KeyboardInterrupt
        return True

    with pytest.raises(KeyboardInterrupt):
        schedule(["fast", "slow"], backend, collect, stopping=told.append)
    assert collected == ["fast"] and stopped == [True] and told == [1]

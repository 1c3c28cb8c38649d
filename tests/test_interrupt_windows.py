"""A Ctrl-C that lands between creating a file and arming its clean-up leaves nothing behind,
and one that lands in the middle of replacing a folder loses neither the old nor the new one.

CI once found a ``.x.lock`` left by a SIGTERM sent just as solve-mfg took its lock; these tests
put the signal exactly in each such window (raised from inside the call that creates the file),
so they fail every time without the fix instead of once in a hundred runs."""

import fcntl
import signal
import tempfile
import threading
import time

import pytest

from mfg.runs import results
from mfg.runs.results import MARKER, out_lock, results_dir


@pytest.fixture(params=["this thread", "another thread"])
def interrupting(request):
    """Wrap a function so that a SIGINT follows it at once (the window under test): sent to
    this thread, or to another one, as a ``kill`` of a process with numpy's OpenBLAS threads
    may be (the kernel gives it to any thread; Python runs the handler in the main thread)."""
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)
    other.start()

    def wrap(real):
        def wrapper(*args, **kwargs):
            value = real(*args, **kwargs)
            if request.param == "this thread":
                signal.raise_signal(signal.SIGINT)
            else:
                signal.pthread_kill(other.ident, signal.SIGINT)
                time.sleep(0.05)  # the main thread's handler runs at its next check: here
            return value
        return wrapper

    yield wrap
    stop.set()
    other.join()


def test_an_interrupt_while_the_lock_is_taken_leaves_no_lock_file(tmp_path, monkeypatch,
                                                                   interrupting):
    monkeypatch.setattr(fcntl, "flock", interrupting(fcntl.flock))
    with pytest.raises(KeyboardInterrupt):
        with out_lock(tmp_path / "deep" / "x"):
            pass  # pragma: no cover (the interrupt arrives before the body)
    assert list(tmp_path.iterdir()) == []  # neither the lock nor the folders made for it


def test_an_interrupt_while_the_stage_is_made_leaves_no_partial_folder(tmp_path, monkeypatch,
                                                                        interrupting):
    monkeypatch.setattr(tempfile, "mkdtemp", interrupting(tempfile.mkdtemp))
    with pytest.raises(KeyboardInterrupt):
        with results_dir(tmp_path / "x", config={}, seed=0):
            pass  # pragma: no cover
    assert list(tmp_path.iterdir()) == []


def test_an_interrupt_during_overwrite_keeps_a_complete_folder(tmp_path, monkeypatch,
                                                               interrupting):
    out = tmp_path / "x"
    with results_dir(out, config={"run": 1}, seed=1) as stage:
        (stage / "metrics.json").write_text("old")
    monkeypatch.setattr(results, "_move_aside", interrupting(results._move_aside))
    with pytest.raises(KeyboardInterrupt):
        with results_dir(out, overwrite=True, config={"run": 2}, seed=2) as stage:
            (stage / "metrics.json").write_text("new")
    # The swap finished before the interrupt was delivered: the new run is in place, whole.
    assert (out / "metrics.json").read_text() == "new" and (out / MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x"]


def test_handlers_and_delivery_are_restored(monkeypatch):
    """After a held window the previous handlers are back, and a signal that came inside it
    reaches them once, after the window."""
    calls = []
    before = signal.signal(signal.SIGTERM, lambda s, f: calls.append(s))
    try:
        with results.signals_held():
            signal.raise_signal(signal.SIGTERM)
            signal.raise_signal(signal.SIGTERM)
            time.sleep(0.01)
            assert calls == []  # held
        assert calls == [signal.SIGTERM]  # delivered once, after the window
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGTERM, before)

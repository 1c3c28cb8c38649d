"""A Ctrl-C that lands between creating a file and arming its clean-up leaves nothing behind,
and one that lands in the middle of replacing a folder loses neither the old nor the new one.

CI once found a ``.x.lock`` left by a SIGTERM sent just as solve-mfg took its lock; these tests
put the signal exactly in each such window (raised from inside the call that creates the file),
so they fail every time without the fix instead of once in a hundred runs."""

import signal
import tempfile

import pytest

from mfg.runs import results
from mfg.runs.results import MARKER, out_lock, results_dir


def _interrupting(real):
    """``real``, followed at once by a SIGINT to this process (the window under test)."""
    def wrapper(*args, **kwargs):
        value = real(*args, **kwargs)
        signal.raise_signal(signal.SIGINT)
        return value
    return wrapper


def test_an_interrupt_while_the_lock_is_taken_leaves_no_lock_file(tmp_path, monkeypatch):
    monkeypatch.setattr(results.fcntl, "flock", _interrupting(results.fcntl.flock))
    with pytest.raises(KeyboardInterrupt):
        with out_lock(tmp_path / "deep" / "x"):
            pass  # pragma: no cover (the interrupt arrives before the body)
    assert list(tmp_path.iterdir()) == []  # neither the lock nor the folders made for it


def test_an_interrupt_while_the_stage_is_made_leaves_no_partial_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(results.tempfile, "mkdtemp", _interrupting(tempfile.mkdtemp))
    with pytest.raises(KeyboardInterrupt):
        with results_dir(tmp_path / "x", config={}, seed=0):
            pass  # pragma: no cover
    assert list(tmp_path.iterdir()) == []


def test_an_interrupt_during_overwrite_keeps_a_complete_folder(tmp_path, monkeypatch):
    out = tmp_path / "x"
    with results_dir(out, config={"run": 1}, seed=1) as stage:
        (stage / "metrics.json").write_text("old")
    monkeypatch.setattr(results, "_move_aside", _interrupting(results._move_aside))
    with pytest.raises(KeyboardInterrupt):
        with results_dir(out, overwrite=True, config={"run": 2}, seed=2) as stage:
            (stage / "metrics.json").write_text("new")
    # The swap finished before the interrupt was delivered: the new run is in place, whole.
    assert (out / "metrics.json").read_text() == "new" and (out / MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x"]

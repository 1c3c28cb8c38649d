"""issue 23, row 14: results folders and files respect the umask (mkstemp and mkdtemp alone
make them 0600 and 0700, so a colleague in the group could not read a shared folder)."""

from __future__ import annotations

import os
import stat

import pytest
from tiny_runs import greedy_run


@pytest.mark.parametrize(("umask", "folder", "file"), [(0o022, 0o755, 0o644),
                                                        (0o077, 0o700, 0o600)])
def test_results_respect_the_umask(tmp_path, umask, folder, file):
    old = os.umask(umask)
    try:
        assert greedy_run(tmp_path / "o") == 0
    finally:
        os.umask(old)
    out = tmp_path / "o"
    assert stat.S_IMODE(out.stat().st_mode) == folder
    for p in out.rglob("*"):
        assert stat.S_IMODE(p.stat().st_mode) == (folder if p.is_dir() else file), p

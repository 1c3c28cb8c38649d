"""How every command runs: the config machinery (settings with their range and source, TOML,
``--set``), results folders (written beside ``--out``, renamed into place when finished) and
the command-line helpers (one-line errors, exit codes, clean stops)."""

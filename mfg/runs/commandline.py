"""What every command shares: an argument parser whose errors are one line and exit 2, the
``--config`` / ``--set`` options, and a main wrapper that turns user errors into exit code 2
without a traceback, and Ctrl-C or SIGTERM (``kill``, ``timeout``, a scheduler) into the same
clean stop and exit code 130 (as ``mfaoi-sweep`` does)."""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import re
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import NoReturn

from mfg.runs.config import UserInputError, describe
from mfg.runs.parent import end_with_parent
from mfg.runs.progress import plain_interval, set_quiet
from mfg.runs.results import set_command
from mfg.runs.startup import exit_code_after_signal, reset_finished, version_text

# One vocabulary across the commands: where --docs writes when it names no folder, and what
# --workers is when not given (one at a time: the results are the same with N).
DOCS_DIR = "docs/reports"
WORKERS = 1


# Docstrings double as help text; their reStructuredText markup is for the API pages only.
_RST_ROLE = re.compile(r":[a-z]+:`([^`]*)`")
_RST_LITERAL = re.compile(r"``([^`]*)``")


def plain_text(text: str) -> str:
    """``text`` without reStructuredText markup: ``:mod:`x```, double and single backticks."""
    return _RST_LITERAL.sub(r"\1", _RST_ROLE.sub(r"\1", text)).replace("`", "")


class _NoProgress(argparse.Action):
    """``--no-progress``: no bar and no progress lines anywhere in this run (the switch is
    the progress module's, so every bar and line of the command obeys it, whichever parser
    of a subcommand tree saw the option)."""

    def __init__(self, option_strings, dest, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=False, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, True)
        set_quiet(True)


# One metavar per option across the commands: an option that takes the same kind of value
# shows the same placeholder in every --help (Parser.add_argument fills it in).
METAVARS = {"--train-episodes": "N", "--eval-episodes": "K", "--num-seeds": "N",
            "--methods": "M,M,...", "--docs": "DIR", "--budget": "NAME", "--out": "DIR",
            "--solution": "DIR", "--config": "FILE", "--set": "KEY=VALUE", "--workers": "N"}


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage dump) and exit code 2, no abbreviated options
    (a typo such as --train-episode is refused, not taken for --train-episodes), --version and
    --no-progress on every command and subcommand, and help in plain text."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        add_version(self)  # every command and subcommand says which release it is
        self.add_argument("--no-progress", action=_NoProgress,
                          help="print no progress bar or progress lines")

    def add_argument(self, *names, **kwargs) -> argparse.Action:
        """argparse's, with the metavar of :data:`METAVARS` for an option it lists."""
        shown = next((METAVARS[n] for n in names if n in METAVARS), None)
        takes_value = kwargs.get("action") in (None, "store", _Deprecated)
        if shown is not None and takes_value and "choices" not in kwargs:
            if kwargs.setdefault("metavar", shown) != shown:
                raise ValueError(f"{names[0]}: metavar {kwargs['metavar']!r}, not {shown!r}")
        return super().add_argument(*names, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")

    def format_help(self) -> str:
        return plain_text(super().format_help())


class _Deprecated(argparse.Action):
    """An old option name kept for one release: it sets the new option's value and says, once,
    on stderr, which name replaces it."""

    def __init__(self, option_strings, dest, new: str = "", **kwargs) -> None:
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(f"{parser.prog}: warning: {option_string} is deprecated and goes in the next"
              f" release: use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_renamed_option(parser: argparse.ArgumentParser, new: str, old: str,
                       **kwargs) -> None:
    """``new`` with ``kwargs`` (as ``add_argument``), and ``old`` as its deprecated alias:
    the old name still works for one release, with a warning naming the new one."""
    action = parser.add_argument(new, **kwargs)
    parser.add_argument(old, dest=action.dest, action=_Deprecated, new=new,
                        type=kwargs.get("type"), metavar=action.metavar,
                        default=argparse.SUPPRESS, help=f"deprecated name of {new}")


def add_version(parser: argparse.ArgumentParser) -> None:
    """``--version``: the package's version (and the command's name)."""
    parser.add_argument("--version", action="version", version=version_text("%(prog)s"))


def keys_epilog(*classes: tuple[str, type] | tuple[str, type, str]) -> str:
    """The ``--help`` list of every config key, its default and its documentation; a class
    given with a table name (``("Heuristics", HeuristicConfig, "heuristics")``) lists its
    keys as ``--set`` takes them, ``heuristics.KEY``."""
    lines = []
    for title, cls, *table in classes:
        if table:
            lines.append(f"{title} keys (--set {table[0]}.KEY=VALUE, or in the [{table[0]}]"
                         " table of the --config TOML file):")
        else:
            lines.append(f"{title} keys (--set KEY=VALUE, or at the top level of the --config"
                         " TOML file):")
        for key, default, text in describe(cls, f"{table[0]}." if table else ""):
            lines.append(f"  {key} = {default!r}\n      {text}")
    return "\n".join(lines)


def add_config_options(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` and ``--set KEY=VALUE`` (repeatable) of a command that resolves its
    own settings."""
    parser.add_argument("--config", metavar="FILE", help="TOML file of settings")
    add_set_option(parser, "override one setting (repeatable), e.g. num_uavs=20; a table's"
                           " keys take its prefix, TABLE.KEY=VALUE (every key is listed below)")


def add_set_option(parser: argparse.ArgumentParser, text: str) -> None:
    """``--set KEY=VALUE`` (repeatable, into ``overrides``) with the command's own help."""
    parser.add_argument("--set", dest="overrides", metavar="KEY=VALUE", action="append",
                        default=[], help=text)


def add_output_options(parser: argparse.ArgumentParser, seed_help: str | None = None) -> None:
    """``--seed N`` (when the command takes one, with its own help), ``--out DIR`` (the
    results folder to create) and ``--overwrite``: every command that writes one folder."""
    if seed_help is not None:
        parser.add_argument("--seed", type=int, help=seed_help)
    parser.add_argument("--out", required=True, metavar="DIR", help="results folder to create")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing --out folder")


def add_backend_options(parser: argparse.ArgumentParser, backends: Sequence[str],
                        workers_help: str, backend_help: str | None = None) -> None:
    """``--backend`` (one of ``backends``), ``--workers N`` (what N counts: ``workers_help``)
    and ``--ray-address ADDR``: every command that runs its tasks on the experiment engine."""
    parser.add_argument("--backend", choices=tuple(backends), default="local", help=backend_help)
    parser.add_argument("--workers", type=int, default=WORKERS, metavar="N", help=workers_help)
    parser.add_argument("--ray-address", metavar="ADDR", help="join this Ray cluster (e.g. auto"
                        " or HOST:6379); without it --backend ray starts a local instance")


def physical_memory() -> int:
    """This machine's memory in bytes (0 when it cannot be read: then nothing is refused)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 0


def gib(n: float) -> str:
    return f"{n / 2**30:,.1f} GiB"


def check_fits(estimate: float, what: str, limit: int | None = None) -> None:
    """Refuse (exit 2, before anything is allocated or written) when ``estimate`` bytes exceed
    this machine's memory; the message gives the estimate."""
    limit = physical_memory() if limit is None else limit
    if limit and estimate > limit:
        raise UserInputError(f"{what} needs about {gib(estimate)} of memory, more than this"
                             f" machine's {gib(limit)}: make it smaller")


class _Terminate:
    """SIGTERM handler: do what Ctrl-C does now (the SIGINT handler in force: by default a
    KeyboardInterrupt, so partial output is removed; while training, a checkpoint first)."""

    def __call__(self, signum, frame) -> None:  # noqa: ARG002
        handler = signal.getsignal(signal.SIGINT)
        if callable(handler):
            handler(signal.SIGINT, frame)
        else:
            raise KeyboardInterrupt


@contextlib.contextmanager
def _sigterm_as_interrupt():
    term = _Terminate()
    if threading.current_thread() is not threading.main_thread():
        yield  # signals reach the main thread only
        return
    old = signal.signal(signal.SIGTERM, term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def check_working_folder() -> None:
    """Refuse to start in a working folder that was deleted (every relative path would fail
    later with a bare 'No such file or directory')."""
    try:
        os.getcwd()
    except FileNotFoundError:
        raise UserInputError("the working folder no longer exists (deleted or moved): cd into"
                             " an existing folder and run again") from None


def os_error_text(exc: OSError) -> str:
    """One line for a file that could not be made, read or written, naming it (a results
    folder's staging names the folder where the error names no file: a file-size limit, a
    full disk), with the likely cause where the error number says it."""
    where = f" {exc.filename!r}" if getattr(exc, "filename", None) else " a file"
    hint = {errno.EFBIG: " (a file-size limit: see ulimit -f)",
            errno.ENOSPC: " (the disk is full)"}.get(exc.errno, "")
    return f"cannot use{where}: {exc.strerror or exc}{hint}"


def stopped_by_signal(exc: BaseException) -> bool:
    """Whether ``exc`` comes from a stop signal's KeyboardInterrupt: compiled code (numba's
    dispatcher) reports an exception raised while it calls back into Python as a SystemError
    ("returned a result with an exception set") whose context is that interrupt."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def run_command(main: Callable[[Sequence[str] | None], int], prog: str,
                argv: Sequence[str] | None = None) -> int:
    """Run ``main``; a UserInputError becomes one line on stderr and exit code 2, Ctrl-C and
    SIGTERM exit code 130 after the same clean-up."""
    with _sigterm_as_interrupt():
        try:
            set_quiet(False)  # until --no-progress says otherwise (main may run twice)
            reset_finished()
            plain_interval()  # a bad MFAOI_PROGRESS_INTERVAL_S is refused before any work
            check_working_folder()
            set_command(prog)  # recorded in the folders it writes (--overwrite's rule)
            if threading.current_thread() is threading.main_thread():
                end_with_parent()  # a supervised child stops when its supervisor dies
            return main(argv)
        except UserInputError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:  # 0 if its results folder was in place before the signal
            return exit_code_after_signal(prog)
        except SystemError as exc:
            if not stopped_by_signal(exc):
                raise
            return exit_code_after_signal(prog)
        except OSError as exc:
            # A folder that cannot be created or a file that cannot be read or written is the
            # user's input too (e.g. --out under a read-only or missing place).
            print(f"{prog}: error: {os_error_text(exc)}", file=sys.stderr)
            return 2
        finally:
            set_command(None)
            set_quiet(False)

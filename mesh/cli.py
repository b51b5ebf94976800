"""What every entry point shares on its command line: value checks at parse time, ``--help``
with defaults, ``--version``, and one way of failing on bad input.

Why: a user's mistake (a typo, a negative rate, a missing file) must cost one clear line on
stderr and exit status 2, caught before any process or socket exists, never a traceback
from deep inside a run.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import zipfile

DIST = "swarm-mesh"          # the distribution name in pyproject.toml
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class BadInput(ValueError):
    """A command line or file the user gave is wrong; the message is the whole report."""


def version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version as _v
        return _v(DIST)
    except (ImportError, PackageNotFoundError):
        return "0+unknown"


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the hand-wrapped descriptions; appends ``(default: X)`` to every option whose
    help does not already speak of its default and whose default means something."""

    def _get_help_string(self, action):
        text = action.help or ""
        d = action.default
        if ("default" in text.lower() or d is None or d is False or d is argparse.SUPPRESS
                or d == [] or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)".lstrip()


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block) and the shared help formatter; its
    sub-parsers are of the same class."""

    def __init__(self, *a, **kw):
        kw.setdefault("formatter_class", HelpFormatter)
        super().__init__(*a, **kw)

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see --help)\n")


def version_action(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")


# ------------------------------------------------------------------ argparse type= checks
def _number(text: str, kind=float):
    try:
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not {'a whole number' if kind is int else 'a number'}") from None
    if kind is float and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r}: must be finite")
    return v


def finite_float(text: str) -> float:
    return _number(text)


def positive_float(text: str) -> float:
    v = _number(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be > 0")
    return v


def nonneg_float(text: str) -> float:
    v = _number(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be >= 0")
    return v


def probability(text: str) -> float:
    v = _number(text)
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a probability in [0, 1]")
    return v


def nonneg_int(text: str) -> int:
    v = _number(text, int)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be >= 0")
    return v


def positive_int(text: str) -> int:
    v = _number(text, int)
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: must be >= 1")
    return v


def port(text: str) -> int:
    v = _number(text, int)
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a TCP port in [1, 65535]")
    return v


def existing_file(text: str) -> str:
    if not os.path.isfile(text):
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    return text


def npz_file(path: str, what: str = "--policy") -> str:
    """``path`` is a readable ``.npz`` with a ``header`` array (an exported actor); checked
    without numpy so that light processes stay light. Raises BadInput."""
    if not os.path.isfile(path):
        raise BadInput(f"{what} {path}: no such file")
    try:
        with zipfile.ZipFile(path) as z:
            members = set(z.namelist())
    except (zipfile.BadZipFile, OSError) as e:
        raise BadInput(f"{what} {path}: not an .npz file ({e})") from None
    if "header.npy" not in members:
        raise BadInput(f"{what} {path}: not an exported policy (no header array)")
    return path


MACRO_FORMAT = "swarm-mesh-macro/1"      # a learned dispatcher (mode dispatch)


def policy_mode(path: str, what: str = "--policy") -> str:
    """The behaviour that flies the exported actor at ``path``: ``dispatch``, for a learned
    dispatcher (its header says ``MACRO_FORMAT``); any other file is refused. Reads the
    header's JSON without numpy; raises BadInput."""
    import json
    npz_file(path, what)
    try:
        with zipfile.ZipFile(path) as z:
            raw = z.read("header.npy")
        # .npy: magic (6 B), version (2 B), header length (2 B in v1, 4 B from v2), the
        # array header, then the data (here: the UTF-8 JSON bytes)
        wide = raw[6] >= 2
        n = int.from_bytes(raw[8:12] if wide else raw[8:10], "little")
        header = json.loads(raw[(12 if wide else 10) + n:].decode())
        if not isinstance(header, dict):
            raise ValueError("the header is not a JSON object")
    except (zipfile.BadZipFile, OSError, ValueError, UnicodeDecodeError, IndexError) as e:
        raise BadInput(f"{what} {path}: unreadable header ({e})") from None
    if header.get("format") != MACRO_FORMAT:
        raise BadInput(f"{what} {path}: not a learned dispatcher (format "
                       f"{header.get('format')!r}, not {MACRO_FORMAT!r})")
    return "dispatch"


# ------------------------------------------------------------------ running a main
def one_line(text: str) -> str:
    """An error message as one line: source locations of native libraries dropped, newlines
    folded."""
    text = re.sub(r" at /\S+:\d+\.?", "", str(text))
    return " ".join(text.split())


def run_main(fn, argv=None) -> int:
    """Run ``fn(argv)`` the way a user's shell should see it: SystemExit with a message,
    BadInput, ParamError or a connection failure become one line on stderr and status 2;
    Ctrl-C ends quietly with 130; a closed stdout pipe is not an error."""
    from mesh.params import ParamError
    prog = os.path.basename(sys.argv[0]) if argv is None else "swarm"
    if prog == "__main__.py":
        prog = f"python -m {os.path.basename(os.path.dirname(sys.argv[0]))}"
    try:
        return fn(argv)
    except SystemExit as e:
        if e.code is None or isinstance(e.code, int):
            raise
        print(f"{prog}: error: {one_line(e.code)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:                 # a ConnectionError too: test it first
        return 0
    except (BadInput, ParamError, ConnectionError) as e:
        print(f"{prog}: error: {one_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED

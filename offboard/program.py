"""What the project's command-line programs (``offboard``, ``plant-sitl``) share: the class of
usage and environment errors that end a program with one line and exit 2, and ``--version``.

:class:`UsageError` is the base of every error that is the user's input or environment, not
a defect: a refused configuration value, a connection URL that cannot be read, a port another
program holds, a serial device or key file that is missing. Each program's ``main()`` catches
it in one place, prints ``<program>: <message>`` and returns :data:`EXIT_USAGE`; the checks
run before anything is written, so such an error leaves no run directory behind.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

EXIT_USAGE = 2
DIST_NAME = "ann-tsmc-offboard"
GIT_TIMEOUT_S = 2.0


class UsageError(Exception):
    """A usage or environment error: the program prints its message on one line, exit 2."""


def count(text: str) -> int:
    """argparse type of a count (``--repeat``, ``--threads``): an integer >= 1, else argparse's
    usage error."""
    import argparse
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1 (got {text!r})")
    return n


def package_version() -> str:
    """The installed distribution's version (importlib.metadata), else the package's own."""
    from importlib import metadata
    try:
        return metadata.version(DIST_NAME)
    except metadata.PackageNotFoundError:
        from . import __version__
        return __version__


def git_commit(package_dir: Path | None = None) -> str | None:
    """The short commit of the checkout the package runs from (``+ "-dirty"`` when tracked
    files have changes), or None: not run from a checkout of this project (an installed
    copy), git missing, or git too slow (``GIT_TIMEOUT_S``). Never raises."""
    pkg = Path(package_dir if package_dir is not None else Path(__file__).parent).resolve()
    root = pkg.parent
    if not (root / "pyproject.toml").is_file():
        return None

    def git(*args: str) -> str | None:
        try:
            r = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                               timeout=GIT_TIMEOUT_S, stdin=subprocess.DEVNULL)
        except (OSError, subprocess.SubprocessError):
            return None
        return r.stdout.strip() if r.returncode == 0 else None

    top = git("rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != root:      # e.g. a venv inside another repository
        return None
    commit = git("rev-parse", "--short", "HEAD")
    if not commit:
        return None
    status = git("status", "--porcelain", "--untracked-files=no")
    return commit + ("-dirty" if status else "")


def version_string(prog: str) -> str:
    commit = git_commit()
    return f"{prog} {package_version()}" + (f" (git {commit})" if commit else "")


def add_version_arg(parser, prog: str) -> None:
    """``--version``: print :func:`version_string` and exit 0 (git is asked only then)."""
    import argparse

    class _Version(argparse.Action):
        def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                     help="print the version (and the git commit of a checkout) and exit"):
            super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

        def __call__(self, parser, namespace, values, option_string=None):
            print(version_string(prog))
            parser.exit(0)

    parser.add_argument("--version", action=_Version)

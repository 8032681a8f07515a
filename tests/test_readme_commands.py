"""The README's commands, as written, are commands the programs take: every ``offboard`` and
``plant-sitl`` line of its ``bash`` blocks, and every inline command without placeholders,
parses with the programs' own argument parsers, and every file it reads exists in a fresh
clone or is written by a README command before it (``--out DIR``)."""

import re
import shlex
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
PROGRAMS = ("offboard", "plant-sitl")
PLACEHOLDER = re.compile(r"\[-|\[,|\.\.\.|\||<|\b[A-Z][A-Z_]{2,}\b")   # [--opt], ..., a|b, <x>, FILE


def _commands():
    """(line, source) in README order: the lines of bash blocks, and inline code spans that
    are a whole command; synopses with placeholders (``[--set K=V ...]``, ``FILE``) are not
    commands."""
    out = []
    for block in re.finditer(r"^```bash\n(.*?)^```", README, re.S | re.M):
        text = block.group(1).replace("\\\n", " ")
        for line in text.splitlines():
            line = line.split("  #")[0].strip()
            for part in re.split(r"&&|;", line):
                part = part.strip()
                if part.startswith(".venv/bin/"):
                    part = part[len(".venv/bin/"):]
                if part.split(" ")[0] in PROGRAMS and not PLACEHOLDER.search(part):
                    out.append((part, "bash block"))
    for span in re.finditer(r"`((?:offboard|plant-sitl) [^`\n]+)`", README):
        cmd = span.group(1)
        words = cmd.split()
        # a whole command (options with their values), not the mention of a command or option
        if (not PLACEHOLDER.search(cmd) and ":" not in words[0] and len(words) >= 3
                and not words[-1].startswith("-")):
            out.append((cmd, "inline"))
    return out


COMMANDS = _commands()


def _argv(cmd: str) -> list[str]:
    argv = shlex.split(cmd.split(" > ")[0].split(" | ")[0], comments=True)
    return [a.replace("~", str(Path.home())) for a in argv]


def test_the_readme_has_commands():
    assert len(COMMANDS) >= 12, COMMANDS


@pytest.mark.parametrize("cmd", [c for c, _ in COMMANDS])
def test_readme_command_parses(cmd):
    argv = _argv(cmd)
    if argv[0] == "offboard":
        from offboard.cli import build_parser
    else:
        from plant_sitl.cli import build_parser
    try:
        build_parser().parse_args(argv[1:])
    except SystemExit as exc:
        if exc.code != 0:          # --help / --version exit 0
            pytest.fail(f"README command does not parse: {cmd}")


def test_readme_commands_read_files_that_exist_or_that_an_earlier_command_writes():
    written: list[Path] = []
    missing = []
    for cmd, _ in COMMANDS:
        argv = _argv(cmd)
        for i, a in enumerate(argv):
            if a == "--out" and i + 1 < len(argv):
                written.append(Path(argv[i + 1]))
        if argv[0] != "offboard" or len(argv) < 3 or argv[1] not in ("inspect", "replay"):
            continue
        f = Path(argv[2])
        if not ((REPO / f).exists() or any(f.is_relative_to(d) for d in written)):
            missing.append(cmd)
    assert missing == [], "README reads files nothing writes: " + "; ".join(missing)

"""Usage and environment errors of both programs (offboard, plant-sitl): a port another socket
holds, a missing serial device, a missing signing key file. Each is one line naming the
problem and what to do, exit 2, and nothing written (no run directory, no SITL logs). Also the
exit-code table in --help and the README, and --version.

Every port here is a free loopback port that the test holds itself, with its own socket."""
from __future__ import annotations

import re
import socket
import subprocess
import sys

import pytest

from offboard.cli import main
from offboard.exit_codes import MEANING, ExitCode
from offboard.transport.endpoint import free_udp_port
from tests.conftest import REPO

TIMEOUT_S = 60


def held_port(reuse: bool = False) -> socket.socket:
    """A UDP socket on a free loopback port (``reuse``: with SO_REUSEADDR, as a first
    instance of the programs set it before they refused a port in use)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if reuse:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", 0))
    return s


def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def sitl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "plant_sitl", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=TIMEOUT_S,
                          stdin=subprocess.DEVNULL)


# ---------------------------------------------------------------- a port in use

@pytest.mark.parametrize("reuse", [False, True], ids=["plain-holder", "reuseaddr-holder"])
def test_offboard_run_refuses_a_port_in_use_and_writes_nothing(tmp_path, capsys, reuse):
    holder = held_port(reuse)
    port = holder.getsockname()[1]
    out = tmp_path / "run"
    try:
        rc = main(["run", "--connect", f"udpin:127.0.0.1:{port}", "--out", str(out), "--no-plots",
                   "--set", "daemon.heartbeat_timeout_s=0.5"])
    finally:
        holder.close()
    line = one_line(capsys.readouterr().err)
    assert rc == 2, line
    assert line.startswith("offboard run: ") and f"127.0.0.1:{port}" in line and "in use" in line
    assert "--connect udpin:" in line                     # what to do
    assert not out.exists()


def test_plant_sitl_refuses_a_port_in_use_and_writes_nothing(tmp_path):
    holder = held_port()
    port = holder.getsockname()[1]
    logs = tmp_path / "sitl"
    try:
        r = sitl("--set", f"sitl.offboard_local_port={port}", "--log-dir", str(logs))
    finally:
        holder.close()
    line = one_line(r.stderr)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "ready" not in r.stdout
    assert line.startswith("plant-sitl: ") and f"127.0.0.1:{port}" in line and "in use" in line
    assert "--instance N" in line and "sitl.offboard_local_port" in line
    assert not logs.exists()


# ---------------------------------------------------------------- missing serial device

def test_offboard_run_with_a_missing_serial_device_is_one_line_exit_2(tmp_path, capsys):
    pytest.importorskip("serial", reason="pyserial (extra 'serial') opens serial devices")
    dev = tmp_path / "ttyACM9"                            # does not exist
    out = tmp_path / "run"
    rc = main(["run", "--connect", f"{dev}:57600", "--out", str(out), "--no-plots"])
    line = one_line(capsys.readouterr().err)
    assert rc == 2, line
    assert f"serial device {dev}" in line and "No such file or directory" in line
    assert not out.exists()


# ---------------------------------------------------------------- missing key file

@pytest.mark.parametrize("command", ["run", "demo"])
def test_a_missing_signing_key_file_is_one_line_exit_2_and_no_run_directory(tmp_path, capsys, command):
    key = tmp_path / "no-such.key"
    out = tmp_path / command
    extra = ["--connect", f"udpin:127.0.0.1:{free_udp_port()}"] if command == "run" else ["--quiet"]
    rc = main([command, "--signing-key", str(key), "--out", str(out), "--no-plots", *extra])
    line = one_line(capsys.readouterr().err)
    assert rc == 2, line
    assert line.startswith(f"offboard {command}: signing key file {key}") and "No such file" in line
    assert not out.exists()


def test_a_refusal_leaves_an_existing_out_directory_as_it_was(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me\n")
    rc = main(["run", "--signing-key", str(tmp_path / "missing.key"), "--out", str(out)])
    assert rc == 2
    one_line(capsys.readouterr().err)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "keep me\n"


def test_plant_sitl_with_a_missing_signing_key_file_is_one_line_exit_2(tmp_path):
    logs = tmp_path / "sitl"
    r = sitl("--signing-key", str(tmp_path / "missing.key"), "--log-dir", str(logs))
    line = one_line(r.stderr)
    assert r.returncode == 2, r.stdout + r.stderr
    assert line.startswith(f"plant-sitl: signing key file {tmp_path / 'missing.key'}")
    assert not logs.exists()


# ---------------------------------------------------------------- exit codes, --version

def _help(argv) -> str:
    if argv[0] == "plant-sitl":
        from plant_sitl.cli import build_parser
        return build_parser().format_help()
    from offboard.cli import build_parser
    p = build_parser()
    if len(argv) == 1:
        return p.format_help()
    sub = next(a for a in p._actions if a.dest == "command")
    return sub.choices[argv[1]].format_help()


@pytest.mark.parametrize("argv", [["offboard"], ["offboard", "run"], ["offboard", "demo"]],
                         ids=" ".join)
def test_offboard_help_lists_every_exit_code(argv):
    text = _help(argv)
    assert "exit codes:" in text
    for code in ExitCode:
        assert re.search(rf"^\s+{int(code)}  {re.escape(MEANING[code])}$", text, re.M), (code, text)


def test_plant_sitl_help_lists_its_exit_codes():
    text = _help(["plant-sitl"])
    for code, what in ((0, "stopped by SIGINT/SIGTERM"), (1, "unexpected failure"),
                       (2, "port in use")):
        assert re.search(rf"^\s+{code}  .*{re.escape(what)}", text, re.M), text


def test_readme_has_the_exit_code_table():
    readme = (REPO / "README.md").read_text()
    for code in ExitCode:
        assert f"| {int(code)} | {MEANING[code]} |" in readme, code


def _git(*args):
    try:
        r = subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, timeout=10)
    except OSError:
        return None
    return r.stdout.strip() if r.returncode == 0 else None


@pytest.mark.parametrize("prog", ["offboard", "plant-sitl"])
def test_version_names_the_package_version_and_the_checkout(prog, capsys):
    from importlib import metadata
    if prog == "offboard":
        entry = main
    else:
        from plant_sitl.cli import build_parser

        def entry(argv):
            build_parser().parse_args(argv)
    with pytest.raises(SystemExit) as exc:
        entry(["--version"])
    assert exc.value.code == 0
    text = capsys.readouterr().out.strip()
    assert text.startswith(f"{prog} {metadata.version('ann-tsmc-offboard')}")
    commit = _git("rev-parse", "--short", "HEAD")
    if commit is None or _git("rev-parse", "--show-toplevel") != str(REPO):
        assert "(git" not in text                  # not a checkout (or no git): the version only
    else:
        dirty = "-dirty" if _git("status", "--porcelain", "--untracked-files=no") else ""
        assert text.endswith(f"(git {commit}{dirty})"), text


def test_version_without_git_is_the_package_version_only(tmp_path, monkeypatch):
    from offboard import program
    monkeypatch.setenv("PATH", str(tmp_path))            # no git on PATH
    assert program.git_commit() is None
    assert program.version_string("offboard") == f"offboard {program.package_version()}"
    # an installed copy (no pyproject.toml beside the package) asks no git at all
    assert program.git_commit(tmp_path / "offboard") is None


def test_version_runs_as_a_program():
    r = subprocess.run([sys.executable, "-m", "offboard", "--version"], cwd=REPO,
                       capture_output=True, text=True, timeout=TIMEOUT_S)
    assert r.returncode == 0 and r.stdout.startswith("offboard "), r.stdout + r.stderr


@pytest.mark.parametrize("argv", [["bench", "sim", "--repeat", "0"], ["bench", "batch", "--repeat", "-2"],
                                  ["bench", "sim", "--repeat", "x"]])
def test_a_benchmark_refuses_a_repeat_count_below_one(argv, capsys):
    from offboard.cli import main
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert "argument --repeat: must be an integer >= 1" in capsys.readouterr().err

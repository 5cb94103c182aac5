"""docs/tutorial.md, command by command, on a small crossing written here (a real netconvert run).

Each ``leader ...`` line of the page's ``sh`` blocks runs as it stands, with
smaller budgets appended (argparse takes an option's last value), and the
live view on a free port instead of 8080.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from conftest import write_crossing

ROOT = Path(__file__).resolve().parents[2]
TUTORIAL = ROOT / "docs" / "tutorial.md"

# Smaller budgets per subcommand, appended to the page's command.
BUDGETS = {
    "drive": ["--steps", "5", "--trials", "10", "--no-progress"],
    "train": ["--hours", "0.02", "--total-steps", "20", "--warmup-steps", "10", "--trials", "10",
              "--max-episode-steps", "10", "--log-seconds", "1", "--actors", "1"],
    "eval": ["--runs", "3", "--steps", "4", "--trials", "10", "--no-progress"],
    "viz": ["--steps", "3", "--trials", "10"],
}


def tutorial_commands() -> list[list[str]]:
    """The ``leader`` command lines of the page's ``sh`` blocks, in order, split like a shell would."""
    blocks = re.findall(r"```sh\n(.*?)```", TUTORIAL.read_text(encoding="utf-8"), re.S)
    lines = [line.strip() for block in blocks for line in block.splitlines()]
    return [shlex.split(line) for line in lines if line.startswith("leader ")]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def leader(args: list[str], cwd: Path, env: dict, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "leader_cli.main", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def serve_and_fetch(args: list[str], cwd: Path, env: dict) -> str:
    """Start the live view, fetch its page once, stop it with Ctrl-C; its output."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "leader_cli.main", *args, "--port", str(port)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        lines = []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            lines.append(line)
            if "open http" in line:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}", timeout=10) as page:
                    assert page.status == 200
                break
        else:
            pytest.fail("leader viz did not serve within 60 s:\n" + "".join(lines))
        assert proc.poll() is None, "".join(lines)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            rest = proc.communicate(timeout=20)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            rest = proc.communicate()[0]
    return "".join(lines) + (rest or "")


@pytest.mark.slow
def test_every_command_of_the_tutorial_runs(tmp_path):
    commands = tutorial_commands()
    subcommands = [c[1] for c in commands]
    # The page covers the whole path: import, scene, view, drive, train, evaluate.
    assert subcommands == ["maps", "maps", "maps", "viz", "drive", "train", "eval"], subcommands
    write_crossing(tmp_path / "my.osm")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for command in commands:
        args = command[1:] + BUDGETS.get(command[1], [])
        if command[1] == "viz":
            out = serve_and_fetch(args, tmp_path, env)
            continue
        done = leader(args, tmp_path, env)
        assert done.returncode == 0, f"{shlex.join(command)}\n{done.stdout}\n{done.stderr}"
        assert "Traceback" not in done.stderr
    scene = tmp_path / "my.toml"
    # The crossing holds four routes out, not the five asked (the held-out rule), and the file says why.
    text = scene.read_text()
    assert "test-3" in text and "test-4" not in text and "4 held-out routes written, not the 5 asked" in text
    assert (tmp_path / "runs" / "my" / "last.pt").is_file()
    rows = [json.loads(line) for line in (tmp_path / "results" / "my" / "runs.jsonl").read_text().splitlines()]
    planners = {r["planner"] for r in rows if "planner" in r}
    assert planners == {"uniform", "ttc", "leader"} and all(r["map"] == "my" for r in rows if "planner" in r)
    assert "DESPOT-TTC" in (tmp_path / "results" / "my" / "table.md").read_text()
    assert "Traceback" not in out, out  # the whole output, to tell where a stop went wrong

"""Usage mistakes on every subcommand, run as a user runs them: the installed console script.

Each must end with one error line, exit code 2 and no traceback, whichever click typer brings
(the click package, or typer's own copy from typer 0.26 on). None of them gets as far as loading
a scorer, so each row costs about a second.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = shutil.which("clipswarm-gcs", path=str(Path(sys.executable).parent))

# (arguments, a fragment of the one error line in lower case, whether click's usage line and
# `--help` hint come with it). Click gives them with every usage error but a missing option value,
# which its parser raises without a context; the CLI's own `UserError` (values out of range, a
# missing prompt of `plan` or `fly`) is the error line alone.
MISTAKES = [
    (["flyy", "a diamond"], "no such command 'flyy'. did you mean 'fly'?", True),
    (["sitl", "fakee"], "no such command 'fakee'. did you mean 'fake'?", True),
    (["formation", "a square", "--robot", "8"], "--robot", True),
    (["formation", "a square", "--robots", "abc"], "invalid value for '--robots'", True),
    (["formation", "a square", "--seed", "1.5"], "invalid value for '--seed'", True),
    (["formation", "a square", "--robots", "0"], "robots must be at least 3", False),
    (["formation", "a square", "--method", "nosuch"], "unknown search method 'nosuch'; use one of: paper", False),
    (["formation", "a square", "--warm-start", "some"], "warm start must be one of paper, extended, none", False),
    (["formation", "a square", "--no-warm-start"], "no such option", True),
    (["formation", "a square", "--layout", "nosuch"], "unknown layout 'nosuch'; use one of: outline, found", False),
    (["formation", "a square", "--drawing", "neon"], "drawing must be one of contour, lights, got 'neon'", False),
    (["formation"], "missing argument", True),
    (["formation", "a square", "--out"], "option '--out' requires an argument", False),
    (["plan", "a square", "--fleets", "x.yaml"], "no such option", True),
    (["plan", "a square", "--iterations", "many"], "invalid value for '--iterations'", True),
    (["plan", "a square", "--iterations", "0"], "iterations must be at least 1", False),
    (["plan"], "give either prompts or --formation", False),
    (["plan", "a square", "--method", "nosuch"], "unknown search method 'nosuch'; use one of: paper", False),
    (["plan", "a square", "--layout", "even"], "unknown layout 'even'; use one of: outline, found", False),
    (["plan", "--formation"], "option '--formation' requires an argument", False),
    (["fly", "a square", "--dryrun"], "no such option", True),
    (["fly", "a square", "--rate", "fast"], "invalid value for '--rate'", True),
    (["fly", "a square", "--rate", "1"], "--rate 1 hz must be above", False),
    (["fly", "a square", "--robots", "2"], "robots must be at least 3", False),
    (["fly", "a square", "--robots", "9"], "--robots 9 is more than the 8 vehicles of the built-in fleet", False),
    (["fly", "a square", "--method", "nosuch"], "unknown search method 'nosuch'; use one of: paper", False),
    (["fly", "a square", "--drawing", "neon"], "drawing must be one of contour, lights, got 'neon'", False),
    (["fly"], "nothing to fly: give a prompt", False),
    (["fly", "a square", "--fleet"], "option '--fleet' requires an argument", False),
    (["fly", "a diamond", "--dry-run", "--view", "--view-port", "99999"], "--view-port 99999 must be 0..65535", False),
    (["fly", "a square", "--view", "--view-port", "-1"], "--view-port -1 must be 0..65535", False),
    (["fly", "a square", "--view", "--view-host", " "], "--view-host is empty", False),
    (["fly", "a square", "--max-deviation", "0"], "--max-deviation 0 m must be a number above 0", False),
    (["fly", "a square", "--link-timeout", "-1"], "--link-timeout -1 s must be a number above 0", False),
    (["fly", "a square", "--connect-timeout", "inf"], "--connect-timeout inf s must be a number above 0", False),
    (["fly", "a square", "--preflight-timeout", "nan"], "--preflight-timeout nan s must be a number above 0", False),
    (["fly", "a square", "--min-battery", "101"], "--min-battery 101 must be a percentage, 0..100", False),
    (["replay", "missions/none", "--animation", "a.gif"], "no such option", True),
    (["replay", "missions/none", "--fps", "x"], "invalid value for '--fps'", True),
    (["replay", "missions/none", "--fly", "--rate", "200"], "--rate 200 hz must be above", False),
    (["replay", "missions/none", "--fly", "--max-deviation", "-2"], "--max-deviation -2 m must be", False),
    (["replay", "missions/none", "--view", "--view-port", "65536"], "--view-port 65536 must be 0..65535", False),
    (["replay"], "missing argument", True),
    (["sitl", "fake", "--counts", "3"], "no such option", True),
    (["sitl", "fake", "--count", "abc"], "invalid value for '--count'", True),
    (["sitl", "fake", "--count", "300"], "count must be 1..254", False),
    (["sitl", "fake", "--count"], "option '--count' requires an argument", False),
    (["sitl", "fake", "--view", "--view-port", "70000"], "--view-port 70000 must be 0..65535", False),
]


def run_script(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """The console script with this interpreter's environment (PYTHONPATH included), in `cwd`."""
    assert SCRIPT, f"no clipswarm-gcs console script beside {sys.executable}: pip install -e . first"
    return subprocess.run([SCRIPT, *args], cwd=cwd, env=os.environ.copy(), capture_output=True, text=True,
                          timeout=120)


@pytest.mark.parametrize("args,fragment,hint", MISTAKES, ids=[" ".join(a) for a, _, _ in MISTAKES])
def test_usage_mistake_is_one_error_line_and_exit_2(args: list[str], fragment: str, hint: bool,
                                                    tmp_path: Path) -> None:
    done = run_script(args, tmp_path)
    errors = [line for line in done.stderr.splitlines() if line.lower().startswith("error:")]
    assert (done.returncode, done.stdout) == (2, ""), done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    assert len(errors) == 1 and fragment in errors[0].lower(), done.stderr
    if hint:
        lines = done.stderr.splitlines()
        assert len(lines) == 4, done.stderr
        usage, try_help, blank, error = lines
        assert usage.startswith("Usage: clipswarm-gcs ") and blank == "" and error == errors[0], done.stderr
        assert try_help.startswith("Try 'clipswarm-gcs ") and try_help.endswith(" --help' for help."), done.stderr
    else:
        assert done.stderr.strip() == errors[0], done.stderr
    assert not list(tmp_path.iterdir()), "a usage mistake must not write anything"


@pytest.mark.parametrize("args", [["--help"], ["formation", "--help"], ["sitl", "fake", "--help"]])
def test_help_exits_0(args: list[str], tmp_path: Path) -> None:
    done = run_script(args, tmp_path)
    assert (done.returncode, done.stderr) == (0, ""), done.stderr
    assert "Usage: clipswarm-gcs" in done.stdout

"""``codesign_bo.cli.main`` ends the process without the interpreter's teardown, and loses
nothing by it: exit codes, flushed output, exit handlers and running threads."""

from __future__ import annotations

import subprocess
import sys

import pytest

PRELUDE = "import atexit, sys; atexit.register(lambda: print('handler ran', flush=True)); "


def _main(args: list[str], prelude: str = PRELUDE) -> subprocess.CompletedProcess:
    code = (
        prelude + f"sys.argv = ['codesign-bo', *{args!r}]; from codesign_bo.cli import main; main()"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(
    ("args", "code", "stream", "text"),
    [
        (["--version"], 0, "stdout", "codesign-bo "),
        (["cost", "--batch-size", "0"], 2, "stderr", "error: --batch-size"),
        (["no-such-command"], 2, "stderr", "No such command"),
    ],
)
def test_exit_code_output_and_handlers(args, code, stream, text):
    proc = _main(args)
    assert proc.returncode == code, proc.stderr
    assert text in getattr(proc, stream)
    assert proc.stdout.rstrip().endswith("handler ran")


def test_long_output_to_a_pipe_arrives_whole():
    """Buffered output is flushed before the process ends: the same bytes as typer's own exit
    (a help page of some 3 kB, which stays in a pipe's buffer until flushed)."""
    fast = _main(["cost", "--help"], prelude="import sys; ")
    code = "import sys; sys.argv = ['codesign-bo', 'cost', '--help']; from codesign_bo.cli import app; app()"
    slow = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert fast.returncode == slow.returncode == 0
    assert len(fast.stdout) > 2000 and fast.stdout == slow.stdout


def test_a_running_thread_is_waited_for():
    prelude = (
        "import sys, threading, time; "
        "threading.Thread(target=lambda: (time.sleep(1.0), print('thread done', flush=True)))"
        ".start(); "
    )
    proc = _main(["--version"], prelude=prelude)
    assert proc.returncode == 0
    assert proc.stdout.splitlines()[-1] == "thread done"

"""Fixtures shared by every test folder."""
from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

_STOPPER = ("import os, signal, sys, time; pid = int(sys.argv[1]);"
            "os.kill(pid, signal.SIGSTOP); time.sleep(float(sys.argv[2])); os.kill(pid, signal.SIGCONT)")


@pytest.fixture
def stall_process():
    """``stall_process(seconds)``: stop this whole process (SIGSTOP) for that long.

    A loaded PC does this to a controller: no thread runs, the bus and the
    pseudo-terminal queue up. Returns once the process runs again.
    """
    def stall(seconds: float) -> None:
        t0 = time.monotonic()
        stopper = subprocess.Popen([sys.executable, "-c", _STOPPER, str(os.getpid()), str(seconds)])
        assert stopper.wait(timeout=30 + seconds) == 0
        assert time.monotonic() - t0 >= seconds, "the process was not stopped"
    return stall


@pytest.fixture
def scanhead_analyze():
    """``scanhead_analyze([SCAN, "--out", ...])``: the ``scanhead analyze`` command in this process; its exit code."""
    import argparse

    from scanner import analyze_cli

    def run(argv: list[str]) -> int:
        parser = argparse.ArgumentParser(prog="scanhead")
        analyze_cli.add_commands(parser.add_subparsers(dest="command"))
        args = parser.parse_args(["analyze", *argv])
        return args.func(args)
    return run

"""experiments/resume.sh, the loop the long sweeps run under: one loop per sweep directory, and a
refused second loop leaves the first's stop request (PAUSE) alone."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from .conftest import ROOT

SCRIPT = ROOT / "experiments" / "resume.sh"


def _fake_python(path: Path, body: str) -> Path:
    """A stand-in for `python -m es_atari ...`, so that the loop runs no training."""
    path.write_text(f"#!/bin/sh\n{body}\n")
    path.chmod(0o755)
    return path


def _loop(sweep: Path, python: Path) -> subprocess.CompletedProcess:
    """One run of the loop to its end, over a stand-in python."""
    env = {**os.environ, "SWEEP_DIR": str(sweep), "PY": str(python)}
    command = ["bash", str(SCRIPT), "+sweep=quick"]
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=30)


@pytest.mark.skipif(shutil.which("flock") is None, reason="util-linux's flock is not installed")
def test_a_second_loop_on_one_sweep_directory_is_refused(tmp_path: Path):
    sweep = tmp_path / "sweep"
    env = {**os.environ, "SWEEP_DIR": str(sweep)}
    slow = _fake_python(tmp_path / "slow", "sleep 60")
    first = subprocess.Popen(
        ["bash", str(SCRIPT), "+sweep=quick"],
        env={**env, "PY": str(slow)},
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert first.stdout is not None
        assert "sweep starts" in first.stdout.readline()  # the first loop holds the directory
        (sweep / "PAUSE").touch()  # ask it not to restart
        second = _loop(sweep, slow)
        assert second.returncode == 2
        assert second.stderr.count("\n") == 1 and "already run by another" in second.stderr
        assert (sweep / "PAUSE").exists()  # left for the first loop
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(first.pid, signal.SIGKILL)
        first.wait(timeout=30)
    # SIGKILL reaches the stand-in python, which holds the lock too, a moment after the loop.
    lock, deadline = sweep / ".resume.lock", time.monotonic() + 10
    while (
        subprocess.run(["flock", "-n", str(lock), "true"]).returncode
        and time.monotonic() < deadline
    ):
        time.sleep(0.05)

    # The lock went with the killed loop: a new one runs, and stops when its sweep ends (rc 0).
    third = _loop(sweep, _fake_python(tmp_path / "done", "exit 0"))
    assert third.returncode == 0, third.stderr
    assert "sweep ended: rc 0" in third.stdout

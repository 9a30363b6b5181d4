"""`make install`'s torch: the CPU-only index on an ordinary machine, never a host
at all when the venv or pip's local sources already have it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import ROOT

CPU_INDEX = "https://download.pytorch.org/whl/cpu"


def torch_source(*args: str) -> str:
    out = subprocess.run(
        ["make", "-s", "torch-source", f"PYTHON={sys.executable}", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def venv_of_this_python() -> str:
    return f"VENV={Path(sys.executable).parent.parent}"


def test_an_installed_torch_is_kept():
    assert torch_source(venv_of_this_python()) == "installed"


def test_a_torch_pip_cannot_find_without_an_index_comes_from_the_cpu_index():
    assert torch_source(venv_of_this_python(), "TORCH_SPEC=torch==0.0.1") == CPU_INDEX
    assert torch_source(venv_of_this_python(), "TORCH_SPEC=torch==0.0.1", "TORCH_INDEX=") == (
        "configured"
    )
    other = "https://example.invalid/whl/cpu"  # never contacted: this only prints the choice
    chosen = torch_source(venv_of_this_python(), "TORCH_SPEC=torch==0.0.1", f"TORCH_INDEX={other}")
    assert chosen == other


@pytest.mark.slow
def test_a_fresh_venv_takes_a_local_wheel_without_any_index(tmp_path):
    """Here pip's find-links holds the CPU wheel of torch 2.13.0: `make install` must not ask
    download.pytorch.org (unreachable here) for it."""
    found = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--dry-run",
            "--no-index",
            "--no-deps",
            "-q",
            "--ignore-installed",
            "torch==2.13.0",
        ],
        capture_output=True,
        text=True,
    )
    if found.returncode != 0:
        pytest.skip("no local torch 2.13.0 wheel on this machine (pip's find-links)")
    assert torch_source(f"VENV={tmp_path / 'venv'}") == "local"

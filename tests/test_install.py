"""`make install`'s torch: the CPU-only index on an ordinary machine, never a host
at all when the venv or pip's local sources already have it; and a wheel that installs (not
editable) and trains from any directory."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pandas as pd
import pytest

from es_atari.core import runlog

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


# --- a wheel, installed (not editable) into a fresh venv, trains from outside the checkout -----

# What the wheel is built from: pyproject.toml's packages and the readme its metadata names.
SOURCES = ("pyproject.toml", "README.md", "es_atari", "analysis")


def fresh_venv_with_the_wheel(tmp_path: Path) -> Path:
    """A new venv holding only the wheel of this checkout, installed by pip (not editable); the
    dependencies come from this interpreter's site-packages, appended to the new venv's sys.path
    by a .pth line. A plain path line is not a site directory, so the .pth files in it (this
    checkout's editable install among them) are not run: es_atari can come only from the wheel."""
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(ROOT / name, src / name)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    wheels = tmp_path / "wheels"
    built = subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", wheels, src],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert built.returncode == 0, built.stderr[-2000:]
    (wheel,) = wheels.glob("es_atari-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", venv], check=True, timeout=120)
    python = venv / "bin" / "python"
    installed = subprocess.run(
        [*pip, "--python", python, "install", "--no-deps", "--no-index", wheel],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert installed.returncode == 0, installed.stderr[-2000:]
    site_packages = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    (Path(site_packages) / "deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    return python


@pytest.mark.slow
def test_a_wheel_installed_in_a_fresh_venv_trains_from_outside_the_checkout(tmp_path):
    """`pip install .` (not editable) is enough: the configs and the game table travel in the
    wheel, `python -m es_atari` runs from any directory, and the run lands under that
    directory's runs/, as from a checkout."""
    python = fresh_venv_with_the_wheel(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # not a checkout's either
    where = subprocess.run(
        [python, "-c", "import es_atari.core.confdir as c; print(c.__file__); print(c.CONF_DIR)"],
        capture_output=True,
        text=True,
        cwd=elsewhere,
        timeout=120,
        env=env,
    )
    assert where.returncode == 0, where.stderr[-2000:]
    module, conf = (Path(line) for line in where.stdout.split())
    assert module.is_relative_to(python.parent.parent), module  # the wheel's copy, not ROOT's
    assert not module.is_relative_to(ROOT) and not conf.is_relative_to(ROOT), (module, conf)
    assert (conf / "config.yaml").is_file()

    overrides = ["budget=smoke", "game=Pong", "seed=0", "backend=serial", "evaluate.at_end=false"]
    trained = subprocess.run(
        [python, "-m", "es_atari", *overrides],
        capture_output=True,
        text=True,
        cwd=elsewhere,
        timeout=300,
        env=env,
    )
    assert trained.returncode == 0, trained.stderr[-3000:]
    # config.yaml's hydra.run.dir: runs/<date>/<time>_<game>_<budget>_seed<n>, under the cwd
    (run_dir,) = (elsewhere / "runs").glob("*/*_Pong_smoke_seed0")
    progress = pd.read_csv(run_dir / runlog.PROGRESS_FILE)
    assert progress["generation"].tolist() == [0, 1, 2]  # smoke.yaml's 3 generations
    assert (run_dir / runlog.FINAL_THETA_FILE).is_file()

"""Faults around the training state: a second start while the first is paused in each window
of its start-up, a progress.csv cut short, invalid status.json and run.json, a full disk, a
read-only checkpoints/, a SIGKILL in the middle of a checkpoint write. Each fault ends in one
line, and the run resumes to the parameters of a run never disturbed, in every theta_sha256."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import psutil
import pytest

from es_atari.atari import files as atari_files
from es_atari.core import atomic, checkpoint, lock, runlog

from .conftest import BASE, ROOT, made_once, make_config, shas
from .conftest import run_cli as pool_cli

# serial unless the backend is the point: its start is the quickest, its parameters the same
GENERATIONS = "budget.generations=3"


def run_cli(run_dir: Path, *extra: str) -> subprocess.CompletedProcess:
    return pool_cli(run_dir, "backend=serial", *extra)


PAUSED = ROOT / "tests" / "paused_run.py"


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted run of 3 generations (checkpoints 1, 2 and 3 kept), once for all of
    the session's workers."""

    def run(d: Path) -> None:
        out = run_cli(d / "run", GENERATIONS)
        assert out.returncode == 0, out.stderr

    return made_once(tmp_path_factory, "rundir-faults-reference", run) / "run"


def start_paused(run_dir: Path, log: Path, pause_at: list[str], *extra: str) -> subprocess.Popen:
    """The command line's run, stopped (SIGSTOP) at each point of `pause_at` in turn
    (tests/paused_run.py); its output in `log`."""
    args = [*BASE, GENERATIONS, "backend=serial", *extra, f"hydra.run.dir={run_dir}"]
    with log.open("w") as out:
        return subprocess.Popen(
            [sys.executable, str(PAUSED), *args],
            cwd=ROOT,
            text=True,
            stdout=out,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PAUSE_AT": ";".join(pause_at)},
        )


def wait_stopped(proc: subprocess.Popen, log: Path, timeout: float = 180) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the run ended ({proc.returncode}) before its pause:\n{log.read_text()}")
        with contextlib.suppress(psutil.NoSuchProcess):
            if psutil.Process(proc.pid).status() == psutil.STATUS_STOPPED:
                return
        time.sleep(0.05)
    pytest.fail(f"the run never reached its pause:\n{log.read_text()}")


def resume(proc: subprocess.Popen) -> None:
    os.kill(proc.pid, signal.SIGCONT)


@contextlib.contextmanager
def reaped(proc: subprocess.Popen) -> Iterator[subprocess.Popen]:
    """However the test ends, the run it started is not left stopped."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def snapshot(run_dir: Path) -> dict[str, tuple[int, int, int]]:
    """Every file and folder of the run directory: inode, size, modification time."""
    found = {}
    for folder, dirs, files in os.walk(run_dir):
        for name in dirs + files:
            st = os.stat(Path(folder) / name)
            found[str(Path(folder, name).relative_to(run_dir))] = (
                st.st_ino,
                st.st_size,
                st.st_mtime_ns,
            )
    return found


def errors(output: str) -> list[str]:
    assert "Traceback" not in output, output
    return [line for line in output.splitlines() if line.startswith("error:")]


def said(out: subprocess.CompletedProcess) -> str:
    """What a run said: its log lines (stdout) and its errors (stderr)."""
    return out.stdout + out.stderr


def continue_with(line: str) -> list[str]:
    """The command a line tells the user to run."""
    return shlex.split(line.split("Continue with: ", 1)[1])


def run(argv: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, cwd=ROOT, timeout=300)


def state(run_dir: Path) -> str:
    return runlog.read_json(run_dir / runlog.STATUS_FILE)["state"]


# --- the lock -----------------------------------------------------------------------------------

# Where the first process stands still while a second copy of its command starts.
WINDOWS = [
    "es_atari.core.rundir:open_run",  # the lock taken; nothing else of the run written
    "es_atari.core.rundir:RunDir.set_status",  # .hydra/ written; no status.json yet
    "es_atari.atari.kind:write_run_info",  # status.json "running"; no run.json yet
    "es_atari.core.checkpoint:write_manifest",  # replicas started, checkpoint 0 half-written
    "es_atari.core.runlog:ProgressLog.append@after",  # generation 0 logged
]


@pytest.mark.slow
def test_a_second_start_is_refused_and_changes_nothing_in_every_window_of_the_first(
    tmp_path, reference
):
    d, log = tmp_path / "run", tmp_path / "first.log"
    with reaped(start_paused(d, log, WINDOWS)) as first:
        lock = None
        for window in WINDOWS:
            wait_stopped(first, log)
            before = snapshot(d)
            lock = lock or before[runlog.LOCK_FILE]
            assert before[runlog.LOCK_FILE] == lock  # the one lock file throughout
            seconds = [run_cli(d, GENERATIONS)]
            if window == WINDOWS[0]:  # and one whose config is refused: its clean-up
                seconds.append(run_cli(d, GENERATIONS, "es.sigma=0"))
            assert snapshot(d) == before, window  # truly nothing
            assert (d / runlog.LOCK_FILE).read_text() == f"{first.pid}\n"
            for second in seconds:
                (line,) = errors(second.stderr)
                assert second.returncode == 2, (window, second.stderr)
                if "es.sigma" not in line:
                    assert f"in use by another training process (pid {first.pid})" in line
                    assert "nothing was changed" in line and "run the same command again" in line
            resume(first)
        assert first.wait(timeout=180) == 0, log.read_text()
    assert shas(d) == shas(reference)
    assert state(d) == "finished"


def test_a_lock_taken_on_a_lock_file_its_holder_unlinked_is_taken_again(tmp_path, monkeypatch):
    """The holder of a directory it made for a refused start removes it, lock file and all,
    while it holds it. A process that opened the lock file just before gets the lock on the
    unlinked file when the holder lets go; that lock guards nothing, so it takes the one at
    the path, and a third process is refused."""
    d = tmp_path / "run"
    d.mkdir()
    holder = (d / runlog.LOCK_FILE).open("a+")
    fcntl.flock(holder, fcntl.LOCK_EX)
    flock = fcntl.flock

    def holder_leaves_first(handle, how):  # between this process's open and its flock
        if not holder.closed:
            (d / runlog.LOCK_FILE).unlink()
            d.rmdir()
            holder.close()
        return flock(handle, how)

    monkeypatch.setattr(lock.fcntl, "flock", holder_leaves_first)
    with lock.exclusive(d):
        monkeypatch.setattr(lock.fcntl, "flock", flock)
        with pytest.raises(runlog.RunDirBusy, match=rf"\(pid {os.getpid()}\)"):  # noqa: SIM117
            with lock.exclusive(d):
                pass


# --- progress.csv, status.json, run.json --------------------------------------------------------


def test_a_row_cut_at_any_byte_is_never_taken_for_whole(reference):
    data = (reference / runlog.PROGRESS_FILE).read_bytes()
    last = len(data.splitlines(keepends=True)[-1])
    for cut in range(1, last):
        path = reference.parent / f"cut{cut}.csv"
        path.write_bytes(data[:-cut])
        logged = runlog.read_progress(path)
        assert len(logged.rows) == 2 and logged.damage, cut  # rows 0 and 1 only
        assert "line 4 (generation 2)" in logged.damage
        path.unlink()
    assert runlog.read_progress(reference / runlog.PROGRESS_FILE).damage is None


def copy(reference: Path, to: Path) -> Path:
    shutil.copytree(reference, to)
    return to


@pytest.mark.slow
def test_a_cut_progress_row_is_redone_from_the_checkpoint_before_it(tmp_path, reference):
    d = copy(reference, tmp_path / "run")
    path = d / runlog.PROGRESS_FILE
    cut = path.read_bytes()[:-30]
    path.write_bytes(cut)
    out = run_cli(d, GENERATIONS)
    assert out.returncode == 0 and not errors(said(out)), said(out)
    (line,) = [x for x in said(out).splitlines() if "progress.csv: line 4" in x]
    assert "fields; generations 2 on are redone from checkpoint 2" in line
    assert (d / f"{runlog.PROGRESS_FILE}.damaged").read_bytes() == cut
    assert shas(d) == shas(reference)
    logged = pd.read_csv(path)
    assert logged["worker_failures"].dtype == "int64"
    assert logged["theta_sha256"].str.len().eq(64).all()
    assert state(d) == "finished"


@pytest.mark.slow
def test_a_lost_progress_row_is_redone_before_anything_is_marked_failed(tmp_path, reference):
    d = copy(reference, tmp_path / "run")
    path = d / runlog.PROGRESS_FILE
    path.write_bytes(b"".join(path.read_bytes().splitlines(keepends=True)[:-1]))
    status = runlog.read_json(d / runlog.STATUS_FILE)
    runlog.write_json(d / runlog.STATUS_FILE, {**status, "state": "interrupted"})
    out = run_cli(d, GENERATIONS)
    assert out.returncode == 0 and not errors(said(out)), said(out)
    assert "progress.csv: it ends after generation 1; generations 2 on are redone" in said(out)
    assert shas(d) == shas(reference)
    assert state(d) == "finished"


def test_a_cut_row_with_no_checkpoint_to_redo_it_from_is_refused_before_anything(
    tmp_path, reference
):
    d = copy(reference, tmp_path / "run")
    for generation in (1, 2):  # checkpoint 3 alone is left, as checkpoint.keep=1 leaves it
        checkpoint.remove(d, generation)
    path = d / runlog.PROGRESS_FILE
    path.write_bytes(path.read_bytes()[:-30])
    before = snapshot(d)
    out = run_cli(d, GENERATIONS)
    (line,) = errors(out.stderr)
    assert out.returncode == 2
    assert line.startswith(f"error: {path}: line 4 (generation 2) has ")
    assert "no intact checkpoint of generation 2 or before" in line
    assert "nothing was changed. Restore progress.csv from a copy to continue" in line
    assert f"hydra.run.dir={d}-again" in line
    after = snapshot(d)
    assert after.pop(runlog.LOCK_FILE)[0] == before.pop(runlog.LOCK_FILE)[0]  # its pid, only
    assert after == before and state(d) == "finished"


def test_an_invalid_status_json_of_a_finished_run_is_rebuilt_as_finished(tmp_path, reference):
    d = copy(reference, tmp_path / "run")
    (d / runlog.STATUS_FILE).write_text('{"state": "fini')
    out = run_cli(d, GENERATIONS)
    assert out.returncode == 0 and not errors(said(out)), said(out)
    assert "status.json is not valid JSON" in said(out)
    assert "rebuilt from progress.csv and the checkpoints: finished after generation 2" in said(out)
    assert "not retrained" in said(out)
    assert (d / f"{runlog.STATUS_FILE}.damaged").read_text() == '{"state": "fini'


@pytest.mark.slow
def test_invalid_status_json_and_run_json_are_rebuilt_and_the_run_resumes(tmp_path, reference):
    d = copy(reference, tmp_path / "run")
    (d / runlog.STATUS_FILE).write_bytes(b"\x00" * 40)  # as a crash of the file system leaves it
    (d / runlog.RUN_FILE).write_text('{"game": "Pong", ')
    (d / runlog.FINAL_THETA_FILE).unlink()  # not proved finished: continued from checkpoint 3
    out = run_cli(d, GENERATIONS)
    assert out.returncode == 0 and not errors(said(out)), said(out)
    assert "rebuilt from progress.csv and the checkpoints: interrupted after generation 2" in said(
        out
    )
    assert "run.json is not valid JSON" in said(out)
    info = runlog.read_json(d / runlog.RUN_FILE)
    saved = runlog.read_json(reference / runlog.RUN_FILE)
    assert info["versions"] == saved["versions"] and info["n_params"] == saved["n_params"]
    assert info["ale_id"] == saved["ale_id"] and "rebuilt" in info
    assert shas(d) == shas(reference) and state(d) == "finished"
    assert (d / runlog.FINAL_THETA_FILE).read_bytes() == (
        reference / runlog.FINAL_THETA_FILE
    ).read_bytes()


# --- the run's own writes fail ------------------------------------------------------------------


@contextlib.contextmanager
def tmpfs(path: Path, megabytes: int) -> Iterator[Path]:
    path.mkdir()
    try:
        out = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={megabytes}m", "tmpfs", str(path)],
            capture_output=True,
            text=True,
        )
    except FileNotFoundError:
        pytest.skip("no mount command: a full disk needs a small tmpfs")
    if out.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {out.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def fill(folder: Path) -> Path:
    """Fill the file system of `folder` to its last byte."""
    filler = folder / "filler"
    with filler.open("wb", buffering=0) as f:
        for chunk in (1 << 20, 4096, 1):
            with contextlib.suppress(OSError):
                while f.write(b"\0" * chunk):
                    pass
    assert shutil.disk_usage(folder).free == 0
    return filler


@pytest.mark.slow
def test_a_full_disk_mid_run_is_one_line_and_the_same_disk_resumes_it(tmp_path, reference):
    """On a 140 MB disk: the run starts (its 3 generations need 131 MB, checkpoints included),
    the disk fills after generation 0, and every write fails, status.json's too. The run is
    then continued on that disk, its own checkpoint counted as space it reuses."""
    with tmpfs(tmp_path / "disk", 140) as disk:
        d, log = disk / "run", tmp_path / "first.log"
        after_row = "es_atari.core.runlog:ProgressLog.append@after"
        with reaped(start_paused(d, log, [after_row])) as first:
            wait_stopped(first, log)
            filler = fill(disk)
            resume(first)
            assert first.wait(timeout=120) == 1
        (line,) = errors(log.read_text())
        assert line.startswith(f"error: could not write {d / runlog.STATUS_FILE}: No space left")
        assert "status.json could not record it (No space left on device), so the next start " in (
            line
        )
        assert "the last checkpoint (generation 0) is intact. Continue with: " in line
        again = continue_with(line)
        assert "backend=serial" in again  # what the user typed
        assert state(d) == "running"  # as the line says: it could not be written
        filler.unlink()
        assert shutil.disk_usage(disk).free < pong_need()  # too little, but for its own files
        out = run(again)
        assert out.returncode == 0 and not errors(said(out)), said(out)
        assert "says running, but no process holds the run" in said(out)
        assert "read as interrupted" in said(out)
        assert shas(d) == shas(reference) and state(d) == "finished"


@contextlib.contextmanager
def read_only(folder: Path) -> Iterator[None]:
    """`folder` read-only: a read-only bind mount for root (who ignores permissions), else its
    permissions."""
    if os.geteuid() != 0:
        mode = folder.stat().st_mode
        folder.chmod(0o555)
        try:
            yield
        finally:
            folder.chmod(mode)
        return
    try:
        bound = subprocess.run(["mount", "--bind", str(folder), str(folder)], capture_output=True)
    except FileNotFoundError:
        pytest.skip("no mount command: a read-only folder for root needs a bind mount")
    if bound.returncode != 0:
        pytest.skip(f"cannot bind-mount here: {bound.stderr.decode().strip()}")
    try:
        ro = subprocess.run(["mount", "-o", "remount,bind,ro", str(folder)], capture_output=True)
        if ro.returncode != 0:
            pytest.skip(f"cannot remount read-only here: {ro.stderr.decode().strip()}")
        yield
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["serial", "pool"])
def test_a_read_only_checkpoints_folder_mid_run_is_one_line_whatever_the_backend(
    tmp_path, reference, backend
):
    d, log = tmp_path / "run", tmp_path / "first.log"
    after_row = "es_atari.core.runlog:ProgressLog.append@after"
    with reaped(start_paused(d, log, [after_row], f"backend={backend}")) as first:
        wait_stopped(first, log)
        with read_only(d / runlog.CHECKPOINT_DIR):
            resume(first)
            assert first.wait(timeout=120) == 1
    (line,) = errors(log.read_text())
    failed = f"could not write {d / runlog.CHECKPOINT_DIR / 'ckpt-000001.npz'}: "
    assert failed in line and ("Read-only file system" in line or "Permission denied" in line)
    assert "the last checkpoint (generation 0) is intact. Continue with: " in line
    again = continue_with(line)
    assert f"backend={backend}" in again
    status = runlog.read_json(d / runlog.STATUS_FILE)
    assert status["state"] == "failed" and failed in status["error"]
    out = run(again)
    assert out.returncode == 0 and not errors(said(out)), said(out)
    assert shas(d) == shas(reference) and state(d) == "finished"


def test_a_failed_write_names_its_file_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    def full(*_args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.os, "fsync", full)  # every write goes through core/atomic.py
    target = tmp_path / "status.json"
    with pytest.raises(runlog.WriteError) as e:
        runlog.write_json(target, {"state": "running"})
    assert str(e.value) == f"could not write {target}: No space left on device"
    assert list(tmp_path.iterdir()) == []


# --- leftovers and disk space -------------------------------------------------------------------


@pytest.mark.slow
def test_sigkill_in_checkpoint_writes_leaves_nothing_half_written_after_the_resume(
    tmp_path, reference
):
    """Killed while checkpoint 2's npz is still a temporary file; then, resumed, killed between
    the npz and its manifest. The next start removes both, says so, and resumes bit for bit."""
    d = tmp_path / "run"
    mid_npz = "os:replace~ckpt-000002.npz"  # its temporary file written, not yet renamed
    with reaped(start_paused(d, tmp_path / "1.log", [mid_npz])) as proc:
        wait_stopped(proc, tmp_path / "1.log")
        proc.kill()  # SIGKILL: no handler runs
        proc.wait()
    (temporary,) = [p for p in (d / runlog.CHECKPOINT_DIR).iterdir() if p.suffix == ".tmp"]
    assert temporary.name.startswith(".ckpt-000002.npz.")
    before_manifest = "es_atari.core.checkpoint:write_manifest~generation=2"
    with reaped(start_paused(d, tmp_path / "2.log", [before_manifest])) as proc:
        wait_stopped(proc, tmp_path / "2.log")
        proc.kill()
        proc.wait()
    assert not temporary.exists()
    removed = (
        f"removed 1 leftover file(s) of interrupted writes (15.0 MB): checkpoints/{temporary.name}"
    )
    assert removed in (tmp_path / "2.log").read_text()
    assert orphans(d) == [checkpoint.npz_path(d, 2)]
    out = run_cli(d, GENERATIONS)
    assert out.returncode == 0 and not errors(said(out)), said(out)
    assert (
        "removed 1 leftover file(s) of interrupted writes (15.0 MB): checkpoints/ckpt-000002.npz"
        in said(out)
    )
    assert not [p for p in d.rglob("*") if p.name.endswith(".tmp")]
    assert not orphans(d)
    assert shas(d) == shas(reference) and state(d) == "finished"


def orphans(run_dir: Path) -> list[Path]:
    """Checkpoint npz files without their manifest."""
    found = (run_dir / runlog.CHECKPOINT_DIR).glob("ckpt-*.npz")
    return sorted(p for p in found if not p.with_suffix(".json").exists())


def pong_need(keep: int = 3) -> int:
    """What a smoke Pong run needs on its disk at checkpoint.keep (rundir._check_writable)."""
    n_params = 1_005_670
    per = 3 * 4 * n_params + 128 * 4 * 84 * 84  # theta, Adam's moments; the VBN batch
    return (keep + 1) * per + 4 * n_params + (64 << 20)


def test_free_space_counts_the_runs_own_checkpoints_and_names_what_to_do(
    tmp_path, reference, monkeypatch
):
    from es_atari.core import rundir
    from es_atari.core.config import to_config

    d = copy(reference, tmp_path / "run")
    (d / runlog.CHECKPOINT_DIR / ".ckpt-000004.npz.x1y2.tmp").write_bytes(b"\0" * 1000)
    config = to_config(make_config(*BASE, GENERATIONS))
    n_params, need = 1_005_670, pong_need()
    own = sum(p.stat().st_size for p in (d / runlog.CHECKPOINT_DIR).iterdir())
    free = {"free": need - own}  # the run fits only with its own files counted

    def usage(_path):
        return type("Usage", (), free)()

    monkeypatch.setattr(rundir.shutil, "disk_usage", usage)
    rundir._check_writable(d, config, n_params, None)
    free["free"] = need - own - 1
    with pytest.raises(runlog.RunDirError) as e:
        rundir._check_writable(d, config, n_params, list(BASE))
    line = str(e.value)
    assert (
        f"MB free; its checkpoints need {need / 2**20:,.0f} MB (checkpoint.keep=3: up to 4" in line
    )
    assert "of it in its own files); nothing was changed. Free 1 MB on its disk" in line
    assert f"{shlex.join(BASE)} hydra.run.dir={d} checkpoint.keep=1" in line


def test_docs_say_what_each_run_directory_file_may_lose():
    text = (ROOT / "docs" / "usage.md").read_text()
    section = text.split("## What a run directory may lose", 1)[1].split("\n## ", 1)[0]
    for name in (
        runlog.PROGRESS_FILE,
        runlog.STATUS_FILE,
        runlog.RUN_FILE,
        runlog.LOCK_FILE,
        "checkpoints/",
        runlog.FINAL_THETA_FILE,
        ".hydra/",
        atari_files.REFERENCE_BATCH_FILE,
        "*.damaged",
        ".<name>.<random>.tmp",
    ):
        assert f"`{name}" in section, name

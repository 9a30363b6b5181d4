"""The run-log writer: what a resume keeps of progress.csv."""

from __future__ import annotations

import os

import pytest

from es_atari.core import lock, runlog

from .conftest import PYTHON


def row(generation: int) -> dict:
    values = dict.fromkeys(runlog.PROGRESS_COLUMNS, "")
    # a mean whose shortest repr pandas' default float parser does not give back
    values.update(generation=generation, pop_return_mean=-20.733333333333334 - generation)
    values.update(theta_sha256="0123456789" * 6 + "abcd", eval_return_mean=None)
    return values


def logged(tmp_path, generations: int):
    """progress.csv with rows for generations 0 .. generations - 1."""
    path = tmp_path / runlog.PROGRESS_FILE
    log = runlog.ProgressLog(path)
    for g in range(generations):
        log.append(row(g))
    return path


def test_resume_keeps_logged_rows_byte_for_byte(tmp_path):
    path = logged(tmp_path, 3)
    before = path.read_text().splitlines()

    resumed = runlog.ProgressLog(path)
    resumed.load(keep_below=2)  # generation 2 is after the checkpoint: it is redone
    resumed.append(row(2) | {"workers": 7})
    after = path.read_text().splitlines()

    assert after[:3] == before[:3]  # header and generations 0, 1 untouched
    assert after[3] != before[3] and after[3].startswith("2,")


def test_a_row_is_appended_in_one_write_and_the_file_written_whole_once_a_start(tmp_path):
    path = logged(tmp_path, 2)  # the first row wrote the file whole, the second appended
    inode, first = path.stat().st_ino, path.read_bytes()
    log = runlog.ProgressLog(path)
    log.load(keep_below=2)
    log.append(row(2))  # a start writes it whole once (a new file, renamed into place)
    assert path.stat().st_ino != inode and path.read_bytes().startswith(first)
    inode, before = path.stat().st_ino, path.read_bytes()
    log.append(row(3))  # then appended: the same file, the bytes before untouched
    assert path.stat().st_ino == inode and path.read_bytes().startswith(before)
    assert [r["generation"] for r in runlog.read_progress(path).rows] == ["0", "1", "2", "3"]


def test_a_cut_append_leaves_the_file_as_it_was_and_says_which_file(tmp_path, monkeypatch):
    path = logged(tmp_path, 2)
    before = path.read_bytes()
    real_write = os.write
    monkeypatch.setattr(os, "write", lambda fd, data: real_write(fd, data[: len(data) // 2]))
    log = runlog.ProgressLog(path)
    log.rows, log._whole = [row(0), row(1)], True  # as after two appends
    with pytest.raises(runlog.WriteError, match=f"could not write {path}"):
        log.append(row(2))
    assert path.read_bytes() == before  # the half row was cut away


def test_the_analysis_reads_no_row_a_crash_cut_short(tmp_path):
    from analysis.runs import read_whole_rows

    path = logged(tmp_path, 3)
    path.write_bytes(path.read_bytes()[:-40])  # the last row without its end
    assert read_whole_rows(path)["generation"].tolist() == [0, 1]


def test_resume_refuses_missing_rows_and_foreign_columns(tmp_path):
    path = logged(tmp_path, 1)
    with pytest.raises(runlog.RunDirError, match="lacks rows before generation 2"):
        runlog.ProgressLog(path).load(keep_below=2)
    path.write_text("generation,frames\n0,10\n")
    with pytest.raises(runlog.RunDirError, match="columns"):
        runlog.ProgressLog(path).load(keep_below=1)


def test_a_log_written_without_worker_failures_resumes_with_zeros(tmp_path):
    path = logged(tmp_path, 2)
    lines = path.read_text().splitlines()
    at = lines[0].split(",").index("worker_failures")
    path.write_text(
        "\n".join(",".join(c for i, c in enumerate(x.split(",")) if i != at) for x in lines) + "\n"
    )
    resumed = runlog.ProgressLog(path)
    resumed.load(keep_below=2)
    assert [r["worker_failures"] for r in resumed.rows] == ["0", "0"]
    resumed.append(row(2))
    assert path.read_text().splitlines()[0] == lines[0]  # today's columns, in order


def test_a_run_directory_is_held_by_one_process(tmp_path):
    run_dir = tmp_path / "run"
    held = rf"in use by another training process \(pid {os.getpid()}\)"
    with lock.exclusive(run_dir), pytest.raises(runlog.RunDirError, match=held):  # noqa: SIM117
        with lock.exclusive(run_dir):
            pass
    with lock.exclusive(run_dir):  # released on exit
        pass


def test_a_refused_run_leaves_no_directory_it_created(tmp_path):
    run_dir = tmp_path / "new" / "run"
    with pytest.raises(RuntimeError), lock.exclusive(run_dir):
        raise RuntimeError("refused before anything was written")
    assert not run_dir.exists()


def test_the_command_that_continues_a_sweep_job_runs_that_job_alone(tmp_path):
    from omegaconf import OmegaConf

    from es_atari.core.rundir import RunDir

    (tmp_path / ".hydra").mkdir()
    overrides = ["game=Assault", "seed=0", "+sweep=all_games", "budget=survey"]
    OmegaConf.save(OmegaConf.create(overrides), tmp_path / ".hydra" / "overrides.yaml")
    command = RunDir(tmp_path, {}, None).resume_command()
    assert command == (
        f"{PYTHON} -m es_atari game=Assault seed=0 +sweep=all_games budget=survey "
        f"hydra.mode=RUN hydra.run.dir={tmp_path}"
    )
    OmegaConf.save(OmegaConf.create(overrides[:2]), tmp_path / ".hydra" / "overrides.yaml")
    assert "hydra.mode" not in RunDir(tmp_path, {}, None).resume_command()


@pytest.mark.parametrize(
    "name", ["seed=0", "my run", "it's", 'say "hi"', "back\\slash", "a,b", "[1]"]
)
def test_the_command_that_continues_a_run_survives_the_shell_and_hydras_parser(tmp_path, name):
    """A sweep job's directory ends in seed=<n>: pasted as printed, the command must give Hydra
    this run directory and these overrides, with no grammar error."""
    import shlex

    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf

    from es_atari.core.rundir import RunDir

    run_dir = tmp_path / "Q*Bert" / name
    (run_dir / ".hydra").mkdir(parents=True)
    overrides = ['game="Q*Bert"', "seed=0", "+sweep=all_games", "budget=survey"]
    OmegaConf.save(OmegaConf.create(overrides), run_dir / ".hydra" / "overrides.yaml")
    argv = shlex.split(RunDir(run_dir, {}, None).resume_command())
    assert argv[:3] == [PYTHON, "-m", "es_atari"]
    parsed = {
        o.get_key_element(): o.value() for o in OverridesParser.create().parse_overrides(argv[3:])
    }
    assert parsed == {
        "game": "Q*Bert",
        "seed": 0,
        "+sweep": "all_games",
        "budget": "survey",
        "hydra.mode": "RUN",
        "hydra.run.dir": str(run_dir),
    }


def test_a_stopped_run_without_a_checkpoint_is_not_offered_a_command_that_is_refused(tmp_path):
    import shutil

    from omegaconf import OmegaConf

    from es_atari.core.rundir import RunDir
    from tests.conftest import ROOT

    (tmp_path / ".hydra").mkdir()
    OmegaConf.save(OmegaConf.create(["game=Pong"]), tmp_path / ".hydra" / "overrides.yaml")
    note = RunDir(tmp_path, {}, None).last_checkpoint_note()
    assert note.startswith(f"nothing was trained yet. Start it again with: {PYTHON} -m es_atari")
    smoke = ROOT / "runs" / "results" / "smoke" / "Pong" / "seed=0" / runlog.PROGRESS_FILE
    shutil.copy(smoke, tmp_path / runlog.PROGRESS_FILE)  # logged generations, no checkpoint
    note = RunDir(tmp_path, {}, None).last_checkpoint_note()
    assert "Continue with" not in note and "has no intact checkpoint" in note

"""docs/cluster.md's commands, run as written: a block fenced as ```bash head, worker or every
runs on that machine (`every env` first in each of its shells; `interrupt` is stopped with
Ctrl-C after its first generation, as the page says to). Two machines are stood in for by
namespaces (network, PID and mount: each its own processes, `/tmp/ray` and home directory)
joined by a veth pair, inside the namespace of tests/test_ray.py's `in_namespace`; `scp` between
them is a copy from the head's home. The test fails when the page and the code disagree: a
command that fails, a run whose parameters are not serial's, a resume that starts again.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import ROOT
from .test_hashes import SMOKE_SHA256
from .test_ray import in_namespace, needs_cluster, shas

DOC = ROOT / "docs" / "cluster.md"
FENCE = re.compile(r"^```bash ((?:head|worker|every)\b[^\n]*)\n(.*?)^```", re.S | re.M)
IPS = {"head": "10.45.0.1", "worker": "10.45.0.2"}
SCP = '#!/bin/sh\n# HOST:PATH, PATH in the head\'s home, to DEST\ncp "$HEAD_HOME/${1#*:}" "$2"\n'


def blocks() -> list[tuple[str, list[str], str]]:
    """(machine, flags, commands) of each marked block, in the page's order."""
    out = []
    for info, body in FENCE.findall(DOC.read_text()):
        machine, *flags = info.split()
        out.append((machine, flags, body))
    return out


def test_the_pages_training_commands_are_valid_configs():
    """Without a cluster: every `python -m es_atari` line of the page composes and validates."""
    from omegaconf import OmegaConf

    from es_atari.core.validation import validate

    from .conftest import make_config

    env = {"HEAD_IP": IPS["head"], "RUNS": "/tmp/runs"}
    texts = [body for _, _, body in blocks()]
    texts += re.findall(r"^```bash\n(.*?)^```", DOC.read_text(), re.S | re.M)  # unmarked too
    lines = [x for t in texts for x in t.splitlines() if x.startswith("python -m es_atari ")]
    assert len(lines) >= 3, lines
    for line in lines:
        words = shlex.split(line.split("#")[0])[3:]
        words = [re.sub(r"\$(\w+)", lambda m: env[m.group(1)], w) for w in words]
        overrides = [w for w in words if not w.startswith("hydra.")]
        validate(OmegaConf.to_object(make_config(*overrides)))
    machines = {machine for machine, _, _ in blocks()}
    assert machines == {"head", "worker", "every"}, machines


@needs_cluster
@pytest.mark.slow
def test_the_documented_commands_run_as_written_on_two_machines(tmp_path):
    in_namespace("tests.test_cluster_docs", "docs", str(tmp_path / "runs"), timeout=540)
    report = json.loads((tmp_path / "report.json").read_text())
    for step in report["steps"]:
        assert step["returncode"] == step["expected"], step
    runs = [s for s in report["steps"] if "hydra.run.dir=" in s["commands"]]
    smoke, _, resumed = (Path(s["run_dir"]) for s in runs)
    assert shas(smoke) == SMOKE_SHA256  # serial's parameters, on two machines
    assert "replicas per node: 10.45.0.1: 1, 10.45.0.2: 1" in runs[0]["output"], runs[0]
    assert "Continue with:" in runs[1]["output"] and runs[1]["logged"] >= 1
    assert "resuming" in runs[2]["output"] and shas(resumed) == SMOKE_SHA256
    assert report["left"] == {"head": [], "worker": []}, report["left"]


# --- what runs inside the namespace ---------------------------------------------------------


class Machine:
    """A stand-in machine: new network, PID and mount namespaces with a tmpfs on /tmp/ray,
    held by a `sleep` that is its PID 1; commands enter it with nsenter."""

    def __init__(self, name: str, home: Path) -> None:
        self.name, self.home = name, home
        home.mkdir(parents=True, exist_ok=True)
        hold = "mkdir -p /tmp/ray && mount -t tmpfs none /tmp/ray && ip link set lo up"
        namespaces = ("--net", "--pid", "--fork", "--kill-child", "--mount", "--mount-proc")
        self.proc = subprocess.Popen(
            ["unshare", *namespaces, "sh", "-c", f"{hold} && exec sleep 3600"]
        )
        import psutil

        deadline = time.time() + 30
        while time.time() < deadline:
            children = psutil.Process(self.proc.pid).children()
            if children and children[0].cmdline()[:1] == ["sleep"]:
                self.pid = children[0].pid
                return
            time.sleep(0.05)
        raise RuntimeError(f"machine {name} did not start")

    def command(self, script: str) -> list[str]:
        entered = ["nsenter", "-t", str(self.pid), "-n", "-p", "-m", "--"]
        return [*entered, "sh", "-ec", f"cd {shlex.quote(str(ROOT))}\n{script}"]

    def env(self, head: Machine, bin_dir: Path) -> dict[str, str]:
        path = f"{bin_dir}:{Path(sys.executable).parent}:{os.environ['PATH']}"
        return {
            **os.environ,
            "HOME": str(self.home),
            "HEAD_HOME": str(head.home),
            "NODE_IP": IPS[self.name],
            "PATH": path,
        }

    def ray_processes(self) -> list[str]:
        found = subprocess.run(
            # zombies (state Z) have ended: the stand-in's PID 1, a sleep, does not reap them
            self.command(
                "ps -eo stat=,args= | grep -E 'raylet|gcs_server|ray::' | grep -v '^Z' || true"
            ),
            capture_output=True,
            text=True,
        )
        return [x for x in found.stdout.splitlines() if x.strip() and "grep" not in x]

    def close(self) -> None:
        self.proc.kill()  # --kill-child: its namespace's processes end with it
        self.proc.wait(timeout=30)


def _step(machine: Machine, script: str, env: dict, flags: list[str], step: dict) -> None:
    from es_atari.core import runlog

    if "interrupt" in flags:  # Ctrl-C: SIGINT to the command, as a terminal sends it
        proc = subprocess.Popen(
            machine.command(script),
            env=env,
            text=True,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )
        run_dir = Path(step["run_dir"])
        deadline = time.time() + 240
        while runlog.logged_generations(run_dir) < 1 and proc.poll() is None:
            if time.time() > deadline:
                break
            time.sleep(0.05)
        os.kill(_driver(proc.pid), signal.SIGINT)
        output, _ = proc.communicate(timeout=240)
        step.update(returncode=proc.returncode, expected=130, output=output[-4000:])
        step["logged"] = runlog.logged_generations(run_dir)
        return
    done = subprocess.run(
        machine.command(script), env=env, capture_output=True, text=True, timeout=300
    )
    step.update(returncode=done.returncode, expected=0)
    step["output"] = (done.stdout + done.stderr)[-4000:]


def _driver(pid: int) -> int:
    """The `python -m es_atari` process below `pid` (not the shells and nsenter above it)."""
    import psutil

    found = [
        p
        for p in psutil.Process(pid).children(recursive=True)
        if "es_atari" in " ".join(p.cmdline()) and "-m" in p.cmdline()
    ]
    return min(found, key=lambda p: p.create_time()).pid


def _docs(runs: Path, report: dict) -> None:
    tmp = runs.parent
    bin_dir = tmp / "bin"
    bin_dir.mkdir(parents=True, exist_ok=True)
    (bin_dir / "scp").write_text(SCP)
    (bin_dir / "scp").chmod(0o755)
    machines = {name: Machine(name, tmp / f"home-{name}") for name in IPS}
    report["steps"] = []
    try:
        head, worker = machines["head"], machines["worker"]
        subprocess.run(
            [
                *("ip", "link", "add", "eth0", "netns", str(head.pid), "type", "veth"),
                *("peer", "name", "eth0", "netns", str(worker.pid)),
            ],
            check=True,
        )
        for name, m in machines.items():
            up = f"ip addr add {IPS[name]}/24 dev eth0 && ip link set eth0 up"
            subprocess.run(m.command(up), check=True)
        env_block = "".join(body for machine, flags, body in blocks() if "env" in flags)
        env_block += f"export RUNS={shlex.quote(str(runs))}\n"  # the page says: yours
        for name, flags, body in blocks():
            if "env" in flags:
                continue
            for m in machines.values() if name == "every" else [machines[name]]:
                step = {"machine": m.name, "commands": body}
                dirs = re.findall(r"hydra\.run\.dir=\$RUNS/(\S+)", body)
                if dirs:
                    step["run_dir"] = str(runs / dirs[0])
                _step(m, env_block + body, m.env(head, bin_dir), flags, step)
                report["steps"].append(step)
                if step["returncode"] != step["expected"]:
                    return
        report["left"] = {name: m.ray_processes() for name, m in machines.items()}
    finally:
        for m in machines.values():
            m.close()


def main(name: str, runs: str) -> None:
    report: dict = {}
    try:
        {"docs": _docs}[name](Path(runs), report)
    finally:
        (Path(runs).parent / "report.json").write_text(json.dumps(report))


if __name__ == "__main__":
    main(*sys.argv[1:])

"""The emulated cluster of experiments/scaling_network.py: machines that are network, PID and
mount namespaces of this box (each its own /tmp/ray and /dev/shm), one switch between them
that holds every frame for a delay (experiments/netem/delay_switch.c, in place of netem), Ray
started on them, a node throttled by a cgroup's quota, and a TCP round trip between two."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from es_atari.core.threads import THREAD_ENV
from experiments.scaling_workloads import ROOT

SWITCH_SOURCE = Path(__file__).with_name("netem") / "delay_switch.c"
SUBNET = "10.78.0"
MTU = 9000  # jumbo frames, a cluster LAN's
NODE_CPUS = 2  # each node's --num-cpus: a pool of 2 replicas per node
CGROUP = Path("/sys/fs/cgroup/cpu/es_atari_throttled")
START_S = 120.0  # one `ray start`, or a node that does not show up: the deadline


def ip(i: int) -> str:
    return f"{SUBNET}.{i + 1}"


class Machine:
    """A stand-in machine: new network, PID and mount namespaces (tmpfs on /tmp/ray and
    /dev/shm), held by a `sleep` that is its PID 1; commands enter it with nsenter."""

    def __init__(self, index: int) -> None:
        self.index = index
        hold = (
            "mkdir -p /tmp/ray && mount -t tmpfs none /tmp/ray && mount -t tmpfs none /dev/shm "
            "&& ip link set lo up && exec sleep 86400"
        )
        namespaces = ("--net", "--pid", "--fork", "--kill-child", "--mount", "--mount-proc")
        self.proc = subprocess.Popen(["unshare", *namespaces, "sh", "-c", hold])
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            kids = Path(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children")
            pids = kids.read_text().split() if kids.exists() else []
            if pids and Path(f"/proc/{pids[0]}/cmdline").read_bytes().startswith(b"sleep"):
                self.pid = int(pids[0])
                return
            time.sleep(0.02)
        raise RuntimeError(f"machine {index} did not start in 30 s")

    @property
    def netns(self) -> str:
        return f"/proc/{self.pid}/ns/net"

    def run(self, script: str, env: dict[str, str], timeout: float) -> str:
        entered = ["nsenter", "-t", str(self.pid), "-n", "-p", "-m", "--", "sh", "-ec", script]
        out = subprocess.run(
            entered, env=env, capture_output=True, text=True, timeout=timeout, cwd=ROOT
        )
        if out.returncode:
            tail = (out.stderr or out.stdout).strip().splitlines()[-3:]
            raise RuntimeError(f"machine {self.index}: {script.split()[0]} failed: {tail}")
        return out.stdout

    def start(self, script: str, env: dict[str, str], log: Path) -> subprocess.Popen:
        """`script` in this machine, in the background, its output to `log`."""
        entered = ["nsenter", "-t", str(self.pid), "-n", "-p", "-m", "--", "sh", "-ec", script]
        with open(log, "w") as out:
            return subprocess.Popen(
                entered, env=env, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT
            )

    def pids(self) -> list[int]:
        """Every process of this machine's PID namespace (as this namespace numbers them)."""
        mine = os.readlink(f"/proc/{self.pid}/ns/pid")
        out = []
        for entry in Path("/proc").iterdir():
            if entry.name.isdigit():
                with contextlib.suppress(OSError):
                    if os.readlink(entry / "ns" / "pid") == mine:
                        out.append(int(entry.name))
        return out

    def close(self) -> None:
        self.proc.kill()  # --kill-child: the namespace's processes end with it
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=30)


class Switch:
    """experiments/netem/delay_switch.c over every machine's TAP; `delay(ms)` sets its delay."""

    def __init__(self, machines: list[Machine], build_dir: Path) -> None:
        cc = shutil.which("cc") or shutil.which("gcc")
        if not cc:
            raise SystemExit("error: no C compiler (cc, gcc) to build the delay switch")
        binary = build_dir / "delay_switch"
        subprocess.run([cc, "-O2", "-o", str(binary), str(SWITCH_SOURCE)], check=True)
        self.proc = subprocess.Popen(
            [str(binary), "0", *(m.netns for m in machines)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdout and self.proc.stdin
        if self.proc.stdout.readline().strip() != "ready":
            raise RuntimeError("the delay switch did not start")

    def delay(self, ms: float) -> None:
        assert self.proc.stdout and self.proc.stdin
        self.proc.stdin.write(f"delay {ms * 1000.0}\n")
        self.proc.stdin.flush()
        self.proc.stdout.readline()

    def cut(self, machine: int) -> None:
        """Every frame to or from `machine` dropped, with no reply (a partition)."""
        self._say(f"cut {machine}")

    def heal(self, machine: int) -> None:
        self._say(f"heal {machine}")

    def _say(self, line: str) -> None:
        assert self.proc.stdout and self.proc.stdin
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        if self.proc.stdout.readline().strip() != line:
            raise RuntimeError(f"the delay switch did not take {line!r}")

    def close(self) -> None:
        with contextlib.suppress(Exception):
            assert self.proc.stdin
            self.proc.stdin.close()
            self.proc.wait(timeout=10)
        if self.proc.poll() is None:
            self.proc.kill()


def environment(work: Path) -> dict[str, str]:
    """Every machine's: this venv, one thread each, a shared cache, and a HOME of the run's
    own (`ray start --head` turns on token authentication where ~/.ray/auth_token exists)."""
    venv = str(Path(sys.executable).parent)
    (work / "home").mkdir(exist_ok=True)
    return {
        **os.environ,
        "HOME": str(work / "home"),
        **dict.fromkeys(THREAD_ENV, "1"),
        "PATH": f"{venv}:{os.environ['PATH']}",
        "PYTHONPATH": str(ROOT),
        "ES_ATARI_CACHE": str(work / "cache"),
        "RAY_USAGE_STATS_ENABLED": "0",
    }


@contextlib.contextmanager
def cluster(count: int, work: Path) -> Iterator[tuple[list[Machine], Switch]]:
    """`count` machines on the switch, their addresses up; all of it gone at the end."""
    machines: list[Machine] = []
    switch: Switch | None = None
    try:
        machines = [Machine(i) for i in range(count)]
        switch = Switch(machines, work)
        env = environment(work)
        for m in machines:
            m.run(
                f"ip link set es0 mtu {MTU} up && ip addr add {ip(m.index)}/24 dev es0",
                env,
                30,
            )
        yield machines, switch
    finally:
        for m in machines:
            m.close()
        if switch:
            switch.close()
        with contextlib.suppress(OSError):
            CGROUP.rmdir()


def start_node(m: Machine, env: dict[str, str]) -> None:
    common = f"--num-cpus={NODE_CPUS} --disable-usage-stats --node-ip-address={ip(m.index)}"
    if m.index == 0:
        m.run(f"ray start --head --port=6379 --include-dashboard=false {common}", env, START_S)
    else:
        m.run(f"ray start --address={ip(0)}:6379 {common}", env, START_S)


def throttle(m: Machine, quota: float) -> None:
    """Every process of `m`, and what they start, on `quota` of a core (cgroup v1 cpu)."""
    CGROUP.mkdir(exist_ok=True)
    (CGROUP / "cpu.cfs_period_us").write_text("100000")
    (CGROUP / "cpu.cfs_quota_us").write_text(str(int(quota * 100000)))
    for pid in m.pids():
        with contextlib.suppress(OSError):
            (CGROUP / "cgroup.procs").write_text(str(pid))


ECHO_SERVER = """
import socket
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("{ip}", 5555)); s.listen(); print("listening", flush=True)
c, _ = s.accept(); c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
while d := c.recv(65536):
    c.sendall(d)
"""
ECHO_CLIENT = """
import socket, statistics, time
c = socket.create_connection(("{ip}", 5555), timeout=10)
c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
rtts = []
for _ in range(200):
    t = time.perf_counter()
    c.sendall(b"x" * 100)
    c.recv(100)
    rtts.append(time.perf_counter() - t)
print(statistics.median(rtts))
"""


def round_trip_s(a: Machine, b: Machine, env: dict[str, str]) -> float:
    """The median round trip of 100 bytes over TCP from machine b to machine a."""
    enter = ["nsenter", "-t", str(a.pid), "-n", "--", sys.executable, "-c"]
    server = subprocess.Popen(
        [*enter, ECHO_SERVER.format(ip=ip(a.index))], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        assert server.stdout
        server.stdout.readline()
        return float(b.run(f"python -c '{ECHO_CLIENT.format(ip=ip(a.index))}'", env, 60))
    finally:
        server.kill()
        server.wait()


def busy_cores(seconds: float = 3.0) -> float:
    """Cores the whole box is busy over `seconds` (/proc/stat: every CPU's non-idle time),
    other work on it included: what an idle cluster's daemons take, when nothing else runs."""

    def sample() -> tuple[int, int]:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
        idle = fields[3] + fields[4]  # idle, iowait
        return sum(fields[:8]) - idle, sum(fields[:8])

    busy0, total0 = sample()
    time.sleep(seconds)
    busy1, total1 = sample()
    cores = os.cpu_count() or 1
    return cores * (busy1 - busy0) / max(1, total1 - total0)

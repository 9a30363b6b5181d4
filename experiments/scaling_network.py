"""`python -m experiments.scaling_network --json runs/bench/scaling.json [--nodes 1,2,...]`

The overhead of the real cluster path, measured on an emulated network, beside the model's
prediction (experiments/scaling_model.py, experiments/scaling_dealers.py): 1 to 32 Ray nodes,
each a machine of its own network, PID and mount namespaces (its own /tmp/ray and /dev/shm),
joined by one switch that holds every frame for 0.1, 0.5 or 2 ms one way.

The switch is experiments/netem/delay_switch.c, a learning Ethernet switch in user space over
one TAP device per namespace, built here with the system's C compiler: it stands in for
`tc qdisc add ... netem delay`, which this machine's kernel lacks (no sch_netem, no modules).

Each setting trains the classic kind's CartPole through the real loop (`python -m es_atari
kind=classic ... backend=ray`, a node pool per node): its map, split, tell and checkpoint, with
episodes cut at one step so that what a generation costs is the driver's, the network's and the
nodes' cost per node. A row's measured overhead is the median of progress.csv's generation_s
over the generations after the first, less the workers' CPU time (cpu_s) spread over the CPUs;
the predicted overhead is the model's generation for the same layout, costs and tasks, less the
same. One row throttles one node's processes to a fifth of a core (cgroup v1 `cpu.cfs_quota_us`,
cgroup v2's `cpu.max`).

As root only (namespaces, TAP devices, cgroups); every namespace, the switch and every process
of Ray end in `finally`. Only loopback and the namespaces' own 10.78.0.0/24 are used.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from es_atari.core import checkpoint, runlog, strategy
from es_atari.core.threads import THREAD_ENV
from experiments.scaling_cluster import chunk_divisor, model_costs
from experiments.scaling_dealers import DealerGeneration
from experiments.scaling_model import Layout, Rounds, Update
from experiments.scaling_workloads import ROOT

SWITCH_SOURCE = Path(__file__).with_name("netem") / "delay_switch.c"
SUBNET = "10.78.0"
MTU = 9000  # jumbo frames, a cluster LAN's
NODE_CPUS = 2  # each node's --num-cpus: a pool of 2 replicas per node
DELAYS_MS = (0.1, 0.5, 2.0)
NODES = (1, 2, 4, 8, 16, 32)
THROTTLE_QUOTA = 0.2  # the throttled node's share of a core
CGROUP = Path("/sys/fs/cgroup/cpu/es_atari_throttled")
START_S = 120.0  # one `ray start`, or a node that does not show up: the deadline
RUN_S = 600.0  # one measured training run: the deadline
# The measured run: CartPole through the real loop, a node pool per node, one-step episodes
TRAIN = (
    "kind=classic",
    "game=CartPole",
    "budget=classic_smoke",
    "backend=ray",
    f"backend.replicas_per_actor={NODE_CPUS}",
    "es.episode_cap.mode=fixed",
    "es.episode_cap.initial=1",
    "evaluate.at_end=false",
)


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


def file_costs(work: Path, n_params: int, reps: int = 15) -> dict[str, float]:
    """What the loop writes, timed here on the run directory's file system (medians): a
    replica's checkpoint (checkpoint.save_replica_state, fsynced and hashed) and the driver's
    files a generation (a progress.csv row appended, status.json and the checkpoint manifest
    replaced, each fsynced)."""
    state = strategy.init_state(np.zeros(n_params, dtype=np.float32))
    saves, files = [], []
    (work / "probe.csv").touch()
    for i in range(reps):
        began = time.perf_counter()
        checkpoint.save_replica_state(work / f"probe-{i}.npz", state, np.zeros(4))
        saves.append(time.perf_counter() - began)
        began = time.perf_counter()
        runlog.append_line(work / "probe.csv", "1," * 30 + "\n")
        runlog.write_json(work / "probe-status.json", {"generation": i, "state": "running"})
        runlog.write_json(work / "probe-manifest.json", {"config": {"k": "v" * 2000}})
        files.append(time.perf_counter() - began)
    return {"save_s": statistics.median(saves), "driver_files_s": statistics.median(files)}


def predict(row: dict[str, Any], cal: dict[str, Any], probe: dict[str, float]) -> dict[str, Any]:
    """The model's generation for a measured row: its layout (a pool of NODE_CPUS replicas
    per node, the driver on the head), its tasks at the row's measured CPU time each, one-way
    latency the switch's own plus the delay between nodes, the loop's rounds (the split, the
    tell, a checkpoint every generation), the driver's files; less the same episodes' time."""
    nodes, cpus = row["nodes"], row["nodes"] * NODE_CPUS
    latency = probe["base_one_way_s"] + row["delay_ms"] / 1e3 if nodes > 1 else 0.0
    costs = model_costs(cal, "validation", 0.0, latency)
    apart = row["throttle_quota"] if row["throttled"] else 0.0
    layout = Layout(cpus, nodes, probe["cores"], True, one_box=True, last_apart=apart)
    episodes = [row["cpu_s"] / row["tasks"]] * row["tasks"]
    divisor = chunk_divisor()
    rounds = Rounds(split=True, checkpoint_every=1, save_s=probe["save_s"])
    model = DealerGeneration(
        *(layout, costs, Update(), episodes),
        **dict(chunks=divisor, floor=1.0, divisor=divisor, pipes=True, feed=0.0),
        rounds=rounds,
        local_first=True,
    )
    out = model.run()
    generation = out["seconds_per_generation"] + probe["driver_files_s"]
    marks = model.marks
    return {
        "predicted_generation_s": generation,
        "predicted_overhead_s": generation - row["cpu_s"] / cpus,
        "predicted_play_s": marks["map"],
        "predicted_split_s": marks["split"] - marks["map"],
        "predicted_tell_s": marks["tell_end"] - marks["split"],
        "predicted_checkpoint_s": marks["tell"] - marks["tell_end"],
    }


def measure_run(
    head: Machine, env: dict[str, str], run_dir: Path, nodes: int, generations: int
) -> dict[str, Any]:
    """One training run on the cluster: its generations' times from progress.csv."""
    population = 8 * NODE_CPUS * nodes  # 8 one-step tasks per replica
    overrides = [
        *TRAIN,
        f"backend.address={ip(0)}:6379",
        f"budget.generations={generations + 1}",
        f"es.population={population}",
        f"hydra.run.dir={run_dir}",
    ]
    began = time.perf_counter()
    head.run(f"python -m es_atari {' '.join(overrides)}", env, RUN_S)
    wall = time.perf_counter() - began
    log = pd.read_csv(run_dir / "progress.csv")
    rows = log.iloc[1:]  # the first: actors warming up
    run_name = run_dir.name
    cpus = NODE_CPUS * nodes
    # a generation whole: the step of wall_s between rows takes in the checkpoint and the
    # files written after each row, which generation_s does not
    cycle = log["wall_s"].diff().iloc[1:]
    overhead = cycle - rows["cpu_s"] / cpus
    return {
        "run": run_name,
        "population": population,
        "tasks": population + int(rows["eval_episodes"].median()),
        "generations": len(rows),
        "generation_s": statistics.median(cycle),
        "cpu_s": statistics.median(rows["cpu_s"]),
        **{c: statistics.median(rows[c]) for c in ("play_s", "split_s", "tell_s")},
        "measured_overhead_s": float(overhead.median()),
        "measured_overhead_each_s": [float(x) for x in overhead],
        "run_wall_s": wall,
    }


def measure(
    counts: list[int], delays: list[float], generations: int, work: Path
) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """Every setting's row, growing one cluster from 1 node to the most, the delays at each
    size, then the throttled row; and the probe: the switch's own latency, the file costs."""
    env = environment(work)
    rows: list[dict[str, Any]] = []
    probe: dict[str, float] = {}
    with cluster(max(counts), work) as (machines, switch):
        if len(machines) > 1:
            probe["base_one_way_s"] = round_trip_s(machines[0], machines[1], env) / 2

        def one(nodes: int, delay: float, throttled: bool, name: str) -> None:
            switch.delay(delay)
            row: dict[str, Any] = {"nodes": nodes, "delay_ms": delay, "throttled": int(throttled)}
            if nodes > 1:
                row["round_trip_ms"] = round_trip_s(machines[0], machines[1], env) * 1e3
            if throttled:
                row["throttle_quota"] = THROTTLE_QUOTA
            row |= measure_run(machines[0], env, work / name, nodes, generations)
            rows.append(row)
            print(
                f"[network] {nodes:>2} node(s), {delay} ms{', one throttled' if throttled else ''}"
                f": generation {row['generation_s'] * 1e3:.1f} ms, overhead "
                f"{row['measured_overhead_s'] * 1e3:.1f} ms",
                flush=True,
            )

        started = 0
        for nodes in counts:
            for m in machines[started:nodes]:
                start_node(m, env)
            started = nodes
            for delay in delays if nodes > 1 else [0.0]:
                one(nodes, delay, False, f"run-{nodes}-{delay}")
        nodes = max(counts)
        if nodes > 1:  # the last node on a fifth of a core
            throttle(machines[nodes - 1], THROTTLE_QUOTA)
            one(nodes, DELAYS_MS[1], True, "run-throttled")
        params = json.loads((work / rows[0]["run"] / "run.json").read_text())["n_params"]
        probe |= file_costs(work, int(params))
        probe["cores"] = float(os.cpu_count() or 1)  # every machine's processes share them
    return rows, probe


def repredict(rows: list[dict[str, Any]], cal: dict[str, Any], probe: dict[str, float]) -> None:
    """Each measured row's prediction and error, from the model as it is now. The model's
    per-call costs are the stand-in's (experiments/scaling_calibrate.py); what the real path
    costs a node beyond them (its pool's replicas, the classic kind's tasks, the driver's own
    Python per node) is read off the 1-node row, the calibration row, as seconds per node and
    generation, and added per node to every other row's prediction (on one box, every node's
    CPU adds up). `predicted_model_only_s`: the model without it."""
    probe.setdefault("cores", float(os.cpu_count() or 1))  # a probe from before it was kept
    for row in rows:
        row |= predict(row, cal, probe)
        row["predicted_model_only_s"] = row["predicted_overhead_s"]
    calibration = [r for r in rows if r["nodes"] == 1 and not r["throttled"]]
    per_node = 0.0
    if calibration:
        one = calibration[0]
        per_node = one["measured_overhead_s"] - one["predicted_model_only_s"]
        one["calibration"] = True
    probe["real_path_per_node_s"] = per_node
    for row in rows:
        row["predicted_overhead_s"] = row["predicted_model_only_s"] + per_node * row["nodes"]
        row["error"] = row["predicted_overhead_s"] / row["measured_overhead_s"] - 1.0
        row["error_model_only"] = row["predicted_model_only_s"] / row["measured_overhead_s"] - 1.0


def overhead_validation(
    cal: dict[str, Any], counts: list[int], delays: list[float], generations: int
) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """The rows, measured and predicted (with `cal`, the model's calibration), and the probe."""
    with tempfile.TemporaryDirectory(prefix="es-atari-network-") as tmp:
        rows, probe = measure(counts, delays, generations, Path(tmp))
    repredict(rows, cal, probe)
    for row in rows:
        print(
            f"[network] {row['nodes']:>2} node(s), {row['delay_ms']} ms"
            f"{', one throttled' if row['throttled'] else ''}: overhead measured "
            f"{row['measured_overhead_s'] * 1e3:.1f} ms, predicted "
            f"{row['predicted_overhead_s'] * 1e3:.1f} ms ({row['error']:+.0%})",
            flush=True,
        )
    return rows, probe


def number_list(text: str, kind: type, least: float) -> list:
    try:
        out = [kind(x) for x in text.split(",")]
    except ValueError:
        out = []
    if not out or min(out) < least:
        raise argparse.ArgumentTypeError(
            f"{text!r} is invalid; valid: comma-separated numbers >= {least}"
        )
    return out


def main(argv: list[str] | None = None) -> int:
    from experiments.scaling import Parser  # one-line errors

    parser = Parser(prog="python -m experiments.scaling_network")
    parser.add_argument("--json", type=Path, required=True, help="the scaling JSON to add to")
    parser.add_argument("--nodes", type=lambda t: number_list(t, int, 1), default=list(NODES))
    parser.add_argument(
        "--delays", type=lambda t: number_list(t, float, 0.0), default=list(DELAYS_MS)
    )
    parser.add_argument("--generations", type=int, default=6, help="measured per setting")
    args = parser.parse_args(argv)
    if args.generations < 1:
        parser.error(f"--generations={args.generations} is invalid; valid: an integer >= 1")
    if os.geteuid() != 0:
        raise SystemExit("error: namespaces, TAP devices and cgroups need root")
    result = json.loads(args.json.read_text()) if args.json.is_file() else {}
    if "calibration" not in result:
        raise SystemExit(
            f"error: {args.json} has no calibration; valid: a JSON that "
            "`python -m experiments.scaling --json PATH` wrote"
        )
    rows, probe = overhead_validation(
        result["calibration"], sorted(args.nodes), args.delays, args.generations
    )
    result["overhead_validation"] = rows
    result["overhead_validation_probe"] = probe
    args.json.write_text(json.dumps(result, indent=1, default=float) + "\n")
    print(f"[done] {len(rows)} rows -> {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

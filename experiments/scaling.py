"""`python -m experiments.scaling --json PATH [--figure PNG] [--no-validate] [--quick]`

A cluster model to see past this machine: a discrete-event model of ES generations (Salimans
et al. 2017, §2.1 and Algorithm 2; experiments/scaling_model.py) calibrated from costs measured
here (experiments/scaling_calibrate.py), fed with the episode lengths of committed runs, for two
workloads at 18 to 10,000 CPUs, and checked against measured generations on this machine
(experiments/scaling_validate.py). It writes {"workloads", "validation", "at_1440", ...}.

The workloads, atari_paper and humanoid: experiments/scaling_workloads.py. The model at each
cluster size: experiments/scaling_cluster.py; the sweeps: experiments/scaling_sweep.py; the JSON's
rows, the figure and the summary: experiments/scaling_report.py. This module is the command.

Ray runs inside network and PID namespaces of its own with only `lo` up: as root the module
re-executes itself under `unshare`, so every process of Ray ends with it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from es_atari.core.threads import THREAD_ENV
from experiments.scaling_calibrate import calibrate
from experiments.scaling_cluster import (
    CORES_PER_MACHINE,
    CPUS,
    FETCH_BYTES_PER_S,
    LATENCY_S,
    model_costs,
)
from experiments.scaling_model import Update
from experiments.scaling_report import figure, report, speedup_only, summary
from experiments.scaling_workloads import ROOT

ISOLATED_MARK = "ES_ATARI_SCALING_NS"
WRAPPER = (
    *("unshare", "--net", "--pid", "--fork", "--kill-child", "--mount-proc"),
    *("sh", "-c", 'ip link set lo up && exec "$@"', "sh"),
)


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage block
        options = ", ".join(a.option_strings[-1] for a in self._actions if a.option_strings)
        raise SystemExit(f"error: {message}; valid options: {options}")


def cpu_list(text: str) -> list[int]:
    try:
        out = [int(x) for x in text.split(",")]
    except ValueError:
        out = []
    if not out or min(out) < 1:
        raise argparse.ArgumentTypeError(
            f"--cpus={text!r} is invalid; valid: comma-separated integers >= 1, e.g. 18,1440"
        )
    return out


def isolated() -> bool:
    lines = Path("/proc/net/dev").read_text().splitlines()[2:]
    return {line.split(":")[0].strip() for line in lines} == {"lo"}


def reexec_isolated(argv: list[str]) -> None:
    if os.geteuid() != 0 or not (shutil.which("unshare") and shutil.which("ip")):
        raise SystemExit(
            "error: Ray must run in a network namespace with only lo up; as root this module "
            f"enters one itself; otherwise run: {' '.join(WRAPPER)} {sys.executable} -m "
            f"experiments.scaling {' '.join(argv)}"
        )
    env = {
        **os.environ,
        ISOLATED_MARK: "1",
        **dict.fromkeys(THREAD_ENV, "1"),
        "PYTHONPATH": str(ROOT),
    }
    command = [*WRAPPER, sys.executable, "-m", "experiments.scaling", *argv]
    os.chdir(ROOT)
    os.execvpe(WRAPPER[0], command, env)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = Parser(prog="python -m experiments.scaling", description=__doc__.split("\n\n")[1])
    parser.add_argument("--json", type=Path, required=True, help="where the results go")
    parser.add_argument("--figure", type=Path, help="docs/figures/scaling-efficiency.png")
    parser.add_argument("--no-validate", action="store_true", help="skip the measured generations")
    parser.add_argument("--quick", action="store_true", help="fewer repeats and settings (tests)")
    parser.add_argument("--cpus", type=cpu_list, default=list(CPUS))
    parser.add_argument(
        "--from",
        dest="source",
        type=Path,
        help="reuse this JSON's calibration and validation (no Ray): the model again",
    )
    parser.add_argument("--generations", type=int, default=3, help="measured per setting")
    parser.add_argument(
        "--speedup-only",
        action="store_true",
        help="with --from: model the speedup rows again, keep every other key of the JSON",
    )
    args = parser.parse_args(argv)
    if args.source and not args.source.is_file():
        parser.error(f"--from={str(args.source)!r} is not a file")
    if args.speedup_only and not args.source:
        parser.error("--speedup-only needs --from (the JSON whose other rows it keeps)")
    if args.generations < 1:
        parser.error(f"--generations={args.generations} is invalid; valid: an integer >= 1")
    began = time.perf_counter()
    network: list[dict[str, Any]] = []
    probe: dict[str, float] = {}
    if args.source:
        prior = json.loads(args.source.read_text())
        cal, validation = prior["calibration"], prior["validation"]
        network, probe = (
            prior.get("overhead_validation", []),
            prior.get("overhead_validation_probe", {}),
        )
        if network:  # measured then; predicted by the model as it is now
            from experiments.scaling_network import repredict

            repredict(network, cal, probe)
    else:
        if not isolated():
            if os.environ.get(ISOLATED_MARK):
                raise SystemExit("error: the namespace has interfaces other than lo")
            reexec_isolated(argv)
        cal = calibrate(args.quick, LATENCY_S, FETCH_BYTES_PER_S, CORES_PER_MACHINE)
        validation = []
        if not args.no_validate:
            from experiments.scaling_validate import validate

            print("[validate] measured generations against the model ...", flush=True)
            validation = validate(
                model_costs(cal, "validation", 0.0, 0.0),
                Update(cal["small_update_s"], 0.0, 0.0),
                cal["ray"]["actor_niceness"],
                args.quick,
                args.generations,
            )
            from experiments.scaling_network import DELAYS_MS, NODES, overhead_validation

            print("[validate] the overhead on an emulated network ...", flush=True)
            nodes = [1, 2] if args.quick else list(NODES)
            delays = list(DELAYS_MS[1:2] if args.quick else DELAYS_MS)
            network, probe = overhead_validation(cal, nodes, delays, args.generations)
    print("[model] the workloads ...", flush=True)
    if args.speedup_only:
        modelled = {k: v for k, v in prior.items() if k not in ("validation", "calibration")}
        modelled |= speedup_only(cal, 1 if args.quick else 3)
        modelled.pop("overhead_validation", None)
        modelled.pop("overhead_validation_probe", None)
        modelled.pop("runtime_s", None)
        modelled.pop("modelled_from", None)
    else:
        modelled = report(cal, 1 if args.quick else 3, args.cpus)
    result = {"workloads": modelled.pop("workloads"), "validation": validation, "calibration": cal}
    result |= {"overhead_validation": network, "overhead_validation_probe": probe}
    result |= {"dealer_variants": {}} | modelled  # the sources and the sweeps
    result["runtime_s"] = time.perf_counter() - began
    if args.source:  # the calibration and the validation are the measuring run's, with its time
        measured = {"json": str(args.source), "runtime_s": prior.get("runtime_s")}
        result["modelled_from"] = prior.get("modelled_from", measured)  # through remodels too
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1, default=float) + "\n")
    if args.figure:
        figure(result, args.figure)
    summary(result)
    print(f"[done] {result['runtime_s']:.0f} s -> {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

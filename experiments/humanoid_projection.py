"""`python -m experiments.humanoid_projection [--out DIR]`

The paper's Humanoid scaling figure (Salimans et al. 2017, Figure 1: wall-clock against CPUs)
redrawn for this implementation, as a projection, not a measurement: the committed Humanoid
run's own generations (runs/results/humanoid/Humanoid/seed=0/progress.csv: per generation its
episodes, mean length, the spread of its returns and its cap) put through the cluster model
(experiments/scaling_model.py) with the costs measured in runs/bench/scaling.json, at 18, 72,
144, 720 and 1,440 CPUs (18 a machine), for the `ray` backend as built (`after`: a pool of 18
replicas per node, backend.replicas_per_actor=18, dealt one share each; the gradient once per
machine). Writes DIR/humanoid_projection.json (read by the
report's Humanoid section) and DIR/humanoid_projection.png. About a minute, no Ray.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from experiments.scaling_cluster import LATENCY_S, layout_for, model_costs, simulate
from experiments.scaling_model import Update
from experiments.scaling_workloads import HUMANOID_STEPS_PER_S, ROOT, SEED, gamma_lengths, read_log

RUN = ROOT / "runs/results/humanoid/Humanoid/seed=0"
CALIBRATION = ROOT / "runs/bench/scaling.json"
CPUS = (18, 72, 144, 720, 1440)


def generations(rng: np.random.Generator) -> list[np.ndarray]:
    """Each logged generation's episode CPU times: as many as it played, gamma lengths with
    its mean and its returns' CV (a Humanoid return is ~4-5 per step alive), cut at its cap."""
    log = read_log(RUN / "progress.csv")
    counts = np.diff(log["episodes"].to_numpy(), prepend=0)
    out = []
    for (_, row), n in zip(log.iterrows(), counts, strict=True):
        cv = float(row.pop_return_std / row.pop_return_mean)
        lengths = gamma_lengths(rng, int(n), float(row.pop_length_mean), cv, float(row.episode_cap))
        out.append(lengths / HUMANOID_STEPS_PER_S)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(ROOT / "docs/figures"))
    args = parser.parse_args(argv)
    cal = json.loads(CALIBRATION.read_text())["calibration"]
    u, msg = cal["update"]["humanoid"], cal["ray"]["broadcast"]["humanoid"]
    costs = model_costs(cal, "humanoid", msg["bytes"], LATENCY_S)
    gens = generations(np.random.default_rng(SEED))
    log = read_log(RUN / "progress.csv")
    hours = {}
    for cpus in CPUS:
        total = 0.0
        for episodes in gens:  # the gradient's sum scales with the generation's pairs
            share = len(episodes) / u["population"]
            full = u["gradient_1_s"] * share + u["adam_1_s"]
            update = Update(full, u["adam_1_s"], u["contention"])
            total += simulate("after", layout_for(cpus), costs, update, episodes, dealers=True)[
                "seconds_per_generation"
            ]
        hours[cpus] = total / 3600
    measured_h = float(log["wall_s"].iloc[-1]) / 3600
    timesteps = int(log["steps"].iloc[-1])
    rate = timesteps / float(log["generation_s"].sum())
    out = Path(args.out)
    data = {
        "text": (
            f"This run's {len(gens)} generations ({timesteps:,} timesteps, best evaluation "
            f"{log['eval_return_mean'].max():.0f}; 6,000 not reached) took {measured_h:.2f} h "
            f"on this machine's 2 cores at nice 19 ({rate:,.0f} steps/s in all, against "
            f"{HUMANOID_STEPS_PER_S:,.0f} per idle core). Projected by the "
            "cluster model (experiments/scaling_model.py, costs of runs/bench/scaling.json, "
            f"{HUMANOID_STEPS_PER_S:,.0f} steps/s per CPU) onto the `ray` backend as built: "
            + ", ".join(f"{h * 60:.1f} min on {c:,} CPUs" for c, h in hours.items())
            + f" (a pool of 18 replicas per node; fastest on {min(hours, key=hours.get):,} "
            "CPUs; docs/scaling.md says what bounds it). The paper's Figure 1 is the time to a "
            "score of 6,000 (657 min on 18 cores, 10 min on 1,440); these are the times of the "
            "generations this run has, a smaller quantity. Figure: "
            "docs/figures/humanoid_projection.png."
        ),
        "measured_hours_on_2_cores": round(measured_h, 3),
        "timesteps": timesteps,
        **{f"projected_minutes_on_{c}_cpus": round(h * 60, 2) for c, h in hours.items()},
    }
    (out / "humanoid_projection.json").write_text(json.dumps(data, indent=2) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog(list(hours), [h * 60 for h in hours.values()], "o-", label="this run's generations")
    ax.loglog([2], [measured_h * 60], "s", label="measured here (2 cores)")
    ax.loglog([18, 1440], [657, 10], "k^--", label="paper: to 6,000 (Figure 1)")
    ax.set(xlabel="CPUs", ylabel="minutes", title="Humanoid: projected, not measured")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "humanoid_projection.png", dpi=120)
    print(data["text"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

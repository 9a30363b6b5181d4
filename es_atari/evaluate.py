"""`python -m es_atari.evaluate <run_dir> [evaluate.checkpoint=N] [evaluate.video=true] ...`

Scores a run's parameters with its kind's protocol: for Atari, the way Table 2 scores ES
(Salimans et al. 2017: the deterministic policy "averaged over 10 re-runs with up to 30 random
initial no-ops", es_atari/atari/evaluation.py); for MuJoCo, theta noise-free, normalised by the
observation statistics that go with it (es_atari/mujoco/evaluation.py). The kind says which
workers play which episodes and what the report holds; this module picks the theta, deals the
episodes to a backend's workers (es_atari/core/backends/) like training's, and writes the
report. Evaluation frames are counted there, apart from training frames.

Which theta (`evaluate.checkpoint`):

    (not given)  theta_final.npy if the run has finished training, else its newest valid
                 checkpoint: a run still training, or one stopped mid-way, can be watched
    final        theta_final.npy
    N            the checkpoint of generation N (checkpoints/ckpt-<N>.npz, its sha256 checked)

Where the result goes:

    final theta  eval.json in the run directory: the final evaluation, the one the report
                 reads (an earlier eval.json is kept in evaluations/), with
                 eval_episode0.gif/.mp4 when evaluate.video=true
    checkpoint   never into the run directory (it may be training): by default a directory
                 beside it named for the checkpoint, <run_dir>.eval/ckpt-<N>/ (ckpt-<N>-2/ ...
                 when that one holds a result already), with checkpoint_eval.json and, with
                 evaluate.video=true, episode0.gif/.mp4. evaluate.out=DIR puts them in DIR
                 instead (inside the run directory only if DIR says so)

Videos: the first episode's first `evaluate.video_max_steps` agent steps (es_atari/core/video.py).
Which theta and where its result goes: es_atari/core/snapshot.py.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from es_atari.core.evaluation import EvaluationError, evaluate_run

log = logging.getLogger("es_atari")


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0].startswith("-"):
        print(
            "usage: python -m es_atari.evaluate <run_dir> [evaluate.<key>=<value> ...]\n"
            "  evaluate.checkpoint=final|latest|N  which theta (default: final if the run "
            "finished, else the newest checkpoint)\n"
            "  evaluate.out=DIR  where a checkpoint's evaluation goes (default: "
            "<run_dir>.eval/ckpt-<N>/)\n"
            "  evaluate.video=true  also eval_episode0.gif and .mp4 (a checkpoint: episode0.*)",
            file=sys.stderr,
        )
        return 2
    if not logging.getLogger().handlers and not log.handlers:
        logging.basicConfig(
            level=logging.INFO, format="[%(asctime)s] %(message)s", datefmt="%H:%M:%S"
        )
    try:
        report = evaluate_run(Path(args[0]), args[1:])
    except EvaluationError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    what = "final theta" if report["checkpoint"] is None else f"checkpoint {report['checkpoint']}"
    print(
        f"{report['game']} ({what}): mean {report['mean']:.1f} +- {report['std']:.1f} over "
        f"{len(report['scores'])} episodes ({report['frames']:,} "
        f"{report['unit']}) -> {report['path']}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

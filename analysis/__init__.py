"""The analysis stage: run directories in, Table 2 (Table 1 for MuJoCo runs) and curves out.

It reads run directories only (.hydra/config.yaml, status.json, progress.csv, eval.json, and
run.json where present; schema in docs/run-logs.md), never the training code's internals, so a
report can be rebuilt at any time from what runs left on disk:

    python -m analysis runs/results --out report/    # what `make report` runs
"""

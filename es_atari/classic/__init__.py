"""The classic-control kind: gymnasium's CartPole, Acrobot and Pendulum, played by the paper's
MLP (es_atari/blocks/mlp.py) on normalised observations (es_atari/blocks/obstat.py).

Not an experiment of the paper: a small, real kind that trains in seconds, written the way any
kind is (kind.py's docstring says how a kind plugs into the core, README.md "Adding a kind").
"""

"""Building blocks any kind may import: the paper's MLP policy (mlp.py, §4.1), the running
observation statistics that normalise its input (obstat.py, exact under any merge order), and
what a kind whose state is those statistics gives the core (normalised.py).

They import no kind (a test checks it), so a kind that needs an MLP or normalised observations
imports them from here instead of from another kind.
"""

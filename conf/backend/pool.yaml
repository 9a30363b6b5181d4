# Algorithm 2 on one machine: one replica per worker process; only scalars cross processes.
name: pool
workers: null     # null: one worker per core available to this process
# A worker process that dies (killed, out of memory) is replaced: its tasks are dealt again and
# the new one is rebuilt from the last checkpoint, then replays the updates since (scalars). More
# deaths than this in one generation stop the run (its checkpoint intact); 0: stop at the first.
max_failures_per_generation: 3
# A worker alive but silent is killed as a death above: backend.deadline_s and its defaults are
# in config.yaml, shared with backend=ray.

# Algorithm 2 on one machine: one replica per worker process; only scalars cross processes.
name: pool
workers: null     # null: one worker per core available to this process

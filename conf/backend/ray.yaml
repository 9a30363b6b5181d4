# Algorithm 2 on a Ray cluster (Moritz et al. 2018, "Ray: A Distributed Framework for Emerging AI
# Applications", OSDI): one replica per Ray actor, its own theta and Adam moments; per generation
# only task descriptions and scalar returns travel (`pip install -e ".[ray]"`; es_atari and the
# same package versions installed on every node; the run directory on a file system they all
# share). Each node builds or finds the noise table in its own es.noise.cache_dir and checks it
# against the driver's sha256 before any actor uses it (docs/scaling.md).
name: ray
address: null        # null: start a local Ray and shut it down at the end; auto: the cluster
                     # `ray start` made on this machine; host:port (the head's GCS); ray://host:10001
# How long joining the cluster may take: an address that does not answer by then is refused in
# one line naming it (a TCP probe first, then ray.init); Ctrl-C and SIGTERM stop it at once.
connect_timeout_s: 30
actors: null         # null: as many as the nodes hold, each node's CPUs counted apart
cpus_per_actor: 1    # one emulator and one thread per actor, as a pool worker
# 1: one replica per actor, the driver dealing every actor ranges of tasks. k > 1: each actor a
# process pool of k replicas (k x cpus_per_actor CPUs), fed a generation's tasks range after
# range as its replicas free, which its pool deals to them; a node's CPUs for k makes it a dealer
# per machine
# (docs/scaling.md, "A pool per node").
replicas_per_actor: 1
# Nodes whose CPUs an actor's do not divide (nodes of 1 and 3 CPUs, actors of 2): fit places the
# actors that fit and says in a line which CPUs stay idle; all refuses such a cluster in one
# line naming each node's CPUs. More actors than fit (backend.actors) are refused either way.
placement: fit
# An actor that dies (its process, or its node) is replaced as a pool worker is; more deaths than
# this in one generation stop the run with its checkpoint intact; 0: stop at the first.
max_failures_per_generation: 3
# An actor alive but silent is killed and replaced as above: backend.deadline_s and its
# defaults are in config.yaml, shared with backend=pool.

"""The MuJoCo kind's file beside a run's parameters: the observation statistics the final theta
is played with (the reference code keeps them in the policy's ob_mean / ob_std variables,
openai/evolution-strategies-starter es_distributed/policies.py); written and read by
es_atari/blocks/normalised.py."""

from es_atari.blocks.normalised import OBSTAT_FILE, read_final_norm

__all__ = ["OBSTAT_FILE", "read_final_norm"]

# @package _global_
# The Atari kind, the default: config.yaml's env, policy, es and budget already are Atari's
# (env=atari policy=a3c_ff es=openai budget=local). Adds no key of its own.

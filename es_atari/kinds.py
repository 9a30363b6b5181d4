"""The kinds of environment es-atari trains, by their `env.kind` (es_atari/core/kinds.py).

A kind is a package with one `Kind` object; a new kind is a new package and one line here.
Registered by name only: the package is imported when a run, an evaluation or a check first
asks for it.
"""

from es_atari.core.kinds import register

# A saved config without env.kind is Atari's: every run before MuJoCo was.
register("atari", "es_atari.atari.kind:ATARI", default=True)
register("mujoco", "es_atari.mujoco.kind:MUJOCO")
register("classic", "es_atari.classic.kind:CLASSIC_KIND")

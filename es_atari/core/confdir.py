"""Where the Hydra config tree is, and its top file read without Hydra.

The tree is the checkout's top-level conf/. The package reaches it by es_atari/conf, a link to
../conf, and a wheel build copies it through the link as package data (pyproject.toml), so an
installed copy finds it as a checkout does; this is the one definition of its place, which the
app (`hydra.main`), `compose`, the sweep tools and the tests read. The module imports only
pyyaml, so that the backends (and their worker processes) read the defaults they fall back on
without loading Hydra.
"""

from __future__ import annotations

import copy
import functools
from pathlib import Path
from typing import Any

import yaml

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
DEFAULTS_FILE = CONF_DIR / "config.yaml"


@functools.cache
def _defaults() -> dict[str, Any]:
    with DEFAULTS_FILE.open() as f:
        return yaml.safe_load(f)


def default(group: str) -> dict[str, Any]:
    """config.yaml's values of one group, as written (interpolations unresolved); a copy."""
    return copy.deepcopy(_defaults()[group])


def option(group: str, name: str) -> dict[str, Any]:
    """One option's file of a group (conf/<group>/<name>.yaml), as written."""
    with (CONF_DIR / group / f"{name}.yaml").open() as f:
        return yaml.safe_load(f)

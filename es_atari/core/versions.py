"""The versions a run records (run.json, every checkpoint's manifest): Python's and those of the
libraries whose code decides a run's results."""

from __future__ import annotations

import platform
from importlib import metadata

# The core's own (the ES strategy, the MLP's and the statistics' numba kernels, the config); each
# kind adds the libraries its episodes run on (`Kind.packages`).
CORE_PACKAGES = ("es-atari", "numpy", "numba", "hydra-core")


def packages() -> tuple[str, ...]:
    """The core's libraries, then every registered kind's, each once."""
    from es_atari.core import kinds

    found = [*CORE_PACKAGES, *(p for name in kinds.names() for p in kinds.get(name).packages)]
    return tuple(dict.fromkeys(found))


def versions() -> dict[str, str]:
    return {"python": platform.python_version(), **{name: _version(name) for name in packages()}}


def cluster_versions() -> dict[str, str]:
    """What a Ray node must share with the driver (es_atari/core/backends/ray_cluster.py refuses a
    node that differs): every library that decides a result, and Ray itself."""
    return {**versions(), "ray": _version("ray")}


def differences(node: dict[str, str], driver: dict[str, str]) -> list[str]:
    """'numpy 2.1.0 (the driver: 2.2.6)' for each version the node has and the driver has not."""
    return [
        f"{name} {node.get(name, 'not reported')} (the driver: {version})"
        for name, version in driver.items()
        if node.get(name) != version
    ]


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"

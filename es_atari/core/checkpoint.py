"""Checkpoints: the whole training state, written atomically, checked on load.

A checkpoint of generation g (the state after g generations) is two files in
<run_dir>/checkpoints/:

    ckpt-<g>.npz    written by replica 0 (parameters never cross a process): theta, Adam's m and v
                    and step count, the ES generation, and the run state the kind fixes
                    for the run (Atari: the VBN reference batch)
    ckpt-<g>.json   written by the driver afterwards: the npz's sha256, the driver's counters
                    (frames, steps, episodes, evaluation frames, wall time), the episode cap,
                    MuJoCo's observation statistics, the config and its hash, the package versions

A checkpoint counts only when both files exist and the npz matches its recorded sha256, so a
checkpoint cut short by a crash, a full disk or a bad sector is detected and skipped in favour of
the one before. Random state needs no saving: every random draw of a run comes from
numpy.random.SeedSequence([seed, stream, generation]), so the generation number is the state.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.core import runlog
from es_atari.core.backends.base import WorkerError
from es_atari.core.config import migrate_saved_config
from es_atari.core.strategy import AdamState, ESState

log = logging.getLogger("es_atari")

FORMAT = 1
# The npz key of the run state in checkpoints written until 2026-12-24, read as run_state.
LEGACY_RUN_STATE_KEY = "reference_batch"

# Config keys that do not change a run's results: a resume may change them freely.
RESULT_NEUTRAL = ("backend", "budget", "checkpoint", "evaluate", "resume", "es.noise.cache_dir")


@dataclass
class DriverState:
    generation: int = 0  # generations completed; the next one to run
    frames: int = 0
    steps: int = 0
    episodes: int = 0
    eval_frames: int = 0
    wall_s: float = 0.0
    episode_cap: int = 0
    # The kind's own state after these generations, opaque here: JSON-able, kept, checkpointed
    # and handed to the kind's play and broadcast (MuJoCo: {"obstat": its exact statistics});
    # None for a kind that keeps none (Atari).
    kind_state: dict[str, Any] | None = None

    @classmethod
    def from_saved(cls, saved: dict[str, Any]) -> DriverState:
        """A checkpoint manifest's `driver`, migrated: manifests written before the kind state
        was opaque carry MuJoCo's statistics as `obstat`."""
        fields = dict(saved)
        if "obstat" in fields:  # the old key, kept as the kind's state holds it today
            legacy = fields.pop("obstat")
            fields.setdefault("kind_state", None if legacy is None else {"obstat": legacy})
        return cls(**fields)


@dataclass(frozen=True)
class ReplicaStart:
    """Where a replica starts from instead of the seed (a resume, or a replacement for a worker
    that died): a checkpoint's npz, and the kind's state the driver kept at it."""

    npz_path: str
    kind_state: dict[str, Any] | None

    @classmethod
    def of(cls, manifest: dict[str, Any]) -> ReplicaStart:
        """From a checkpoint's manifest, as `load` and `checked` return it."""
        return cls(manifest["npz_path"], DriverState.from_saved(manifest["driver"]).kind_state)


def _paths(run_dir: Path, generation: int) -> tuple[Path, Path]:
    base = Path(run_dir) / runlog.CHECKPOINT_DIR / f"ckpt-{generation:06d}"
    return base.with_suffix(".npz"), base.with_suffix(".json")


def save_replica_state(path: Path, state: ESState, run_state: np.ndarray) -> str:
    """Write the replica's part (in the replica's process); return the file's sha256."""
    buf = io.BytesIO()
    np.savez(
        buf,
        theta=state.theta,
        adam_m=state.adam.m,
        adam_v=state.adam.v,
        adam_t=np.int64(state.adam.t),
        generation=np.int64(state.generation),
        run_state=run_state,  # what the kind fixes for the run (ReplicaCore.run_state)
    )
    data = buf.getvalue()
    runlog.write_bytes(Path(path), data)
    return hashlib.sha256(data).hexdigest()


def load_replica_state(path: Path) -> tuple[ESState, np.ndarray]:
    with np.load(path, allow_pickle=False) as f:
        state = ESState(
            theta=f["theta"].copy(),
            adam=AdamState(f["adam_m"].copy(), f["adam_v"].copy(), int(f["adam_t"])),
            generation=int(f["generation"]),
        )
        key = "run_state" if "run_state" in f.files else LEGACY_RUN_STATE_KEY
        return state, f[key].copy()


def npz_path(run_dir: Path, generation: int) -> Path:
    return _paths(run_dir, generation)[0]


def write_manifest(
    run_dir: Path,
    driver: DriverState,
    npz_sha256: str,
    config: dict[str, Any],
    versions: dict[str, str],
    keep: int,
) -> Path:
    npz, manifest = _paths(run_dir, driver.generation)
    runlog.write_json(
        manifest,
        {
            "format": FORMAT,
            "generation": driver.generation,
            "npz": npz.name,
            "npz_sha256": npz_sha256,
            "driver": asdict(driver),
            "config_sha256": config_hash(config, saved=False),
            "config": config,
            "rng": "numpy SeedSequence([seed, stream, generation]): no state beyond generation",
            "versions": versions,
        },
    )
    prune(run_dir, keep)
    return manifest


def checkpoints(run_dir: Path) -> list[int]:
    folder = Path(run_dir) / runlog.CHECKPOINT_DIR
    gens = []
    for p in folder.glob("ckpt-*.json"):
        try:
            gens.append(int(p.stem.split("-")[1]))
        except (IndexError, ValueError):
            continue
    return sorted(gens)


def prune(run_dir: Path, keep: int) -> None:
    for generation in checkpoints(run_dir)[:-keep]:
        remove(run_dir, generation)


def orphans(run_dir: Path) -> list[Path]:
    """Checkpoint npz files without their manifest: the driver was stopped (killed, or its
    disk filled) between replica 0's write and its own. They count for nothing (a checkpoint
    is the pair), and that generation's next checkpoint writes both again."""
    folder = Path(run_dir) / runlog.CHECKPOINT_DIR
    return sorted(p for p in folder.glob("ckpt-*.npz") if not p.with_suffix(".json").exists())


def remove(run_dir: Path, generation: int) -> None:
    for p in _paths(run_dir, generation):
        p.unlink(missing_ok=True)


def latest_valid(run_dir: Path, at_most: int | None = None) -> dict[str, Any] | None:
    """The newest checkpoint whose files are complete and match their checksum; of
    generation `at_most` or before, if given."""
    for generation in reversed(checkpoints(run_dir)):
        if at_most is not None and generation > at_most:
            continue
        try:
            return checked(npz_path(run_dir, generation))
        except DamagedCheckpoint as e:
            log.warning("%s; trying the one before", e)
    return None


def restart_point(
    replica_factory: Callable[[ReplicaStart], Callable[[], Any]],
    method: str,
    args: tuple[Any, ...],
) -> Callable[[], Callable[[], Any]] | None:
    """Training's restart point for a backend (es_atari/core/backends/recovery.py `Restart`).
    Once replica 0 has written a checkpoint (save_checkpoint(npz)), a replacement is built from
    it: by `replica_factory(ReplicaStart.of(manifest))`, the way a resumed run builds its
    replicas, with the manifest the driver writes beside the npz right after the call (it holds
    the kind's state the driver keeps). A damaged checkpoint is never started
    from: `checked` refuses it."""
    if method != "save_checkpoint":
        return None
    npz = Path(args[0])

    def point() -> Callable[[], Any]:
        try:
            return replica_factory(ReplicaStart.of(checked(npz)))
        except DamagedCheckpoint as e:
            raise WorkerError(f"{e} ({npz}): no replacement can start from it") from None

    return point


class DamagedCheckpoint(RuntimeError):
    """A checkpoint whose files are missing, unreadable or do not match their checksum."""


def checked(npz: Path) -> dict[str, Any]:
    """The manifest of the checkpoint `npz` (with its `npz_path`), its npz's sha256 checked;
    DamagedCheckpoint names the checkpoint by its generation."""
    name = npz.stem.removeprefix("ckpt-").lstrip("0") or "0"
    try:
        manifest = json.loads(npz.with_suffix(".json").read_text())
        digest = hashlib.sha256(npz.read_bytes()).hexdigest()
    except (OSError, ValueError) as e:
        raise DamagedCheckpoint(f"checkpoint {name} is unreadable ({e})") from None
    if digest != manifest.get("npz_sha256"):
        raise DamagedCheckpoint(
            f"checkpoint {name} is damaged (sha256 {digest[:12]}..., expected "
            f"{str(manifest.get('npz_sha256'))[:12]}...)"
        )
    return {**manifest, "npz_path": str(npz)}


def _flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(tree, dict):
        out: dict[str, Any] = {}
        for key, value in tree.items():
            out.update(_flatten(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: tree}


def _neutral(key: str) -> bool:
    return any(key == n or key.startswith(n + ".") for n in RESULT_NEUTRAL)


def result_config(config: dict[str, Any], *, saved: bool = True) -> dict[str, Any]:
    """The flattened config keys that determine a run's results. A `saved` config (an older
    run's) is migrated first: a key added since, at the value it implied, is the same run;
    today's config (`saved=False`) needs no migration."""
    flat = _flatten(migrate_saved_config(config) if saved else config)
    return {k: v for k, v in flat.items() if not _neutral(k)}


def config_hash(config: dict[str, Any], *, saved: bool = True) -> str:
    canonical = json.dumps(result_config(config, saved=saved), sort_keys=True, default=str)
    return hashlib.sha256(canonical.encode()).hexdigest()


def config_differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """'key: old -> new' for every result-changing key that differs between a saved config
    and today's."""
    a, b = result_config(old), result_config(new, saved=False)
    missing = object()
    return [
        f"{key}: {a.get(key, missing)!r} -> {b.get(key, missing)!r}".replace(
            repr(missing), "(absent)"
        )
        for key in sorted(set(a) | set(b))
        if a.get(key, missing) != b.get(key, missing)
    ]

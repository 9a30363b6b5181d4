"""Joining a Ray cluster, within a deadline (backend.connect_timeout_s), for
es_atari/core/backends/ray.py: the address resolved as Ray resolves it, probed over TCP, then
ray.init in a thread while this one looks for a stop. An address that does not answer is one
line naming it and what was tried; a failure leaves no Ray connected or started (a Ray call
with none connected would start one: ray/_private/auto_init_hook.py, so none is made). A local
Ray (backend.address=null) dies with the thread that started it, so that thread lives until
`shutdown`: the local Ray ends with the driver, SIGKILL included, and not before."""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import ray

from es_atari.core.backends import CapacityError, StoppedAtStart

_starters: list[threading.Event] = []  # set by shutdown(): a local Ray's starting thread ends
POLL_S = 0.1  # how often a connect that waits looks for a stop (Ctrl-C, SIGTERM)
VALID_ADDRESS = "auto (a cluster `ray start` made on this machine), host:port or ray://host:10001"


class ConnectError(CapacityError):
    """backend.address names no cluster this process can join: a setting to change."""


def connect(address: str | None, timeout_s: float) -> bool:
    """Join the cluster at `address`, or start a local Ray (None: a new instance, never one
    found on this machine), within `timeout_s` (backend.connect_timeout_s). True if this
    process started Ray (and must shut it down). An address that does not answer is a
    ConnectError in one line; a failure leaves no Ray connected or started, and a stop asked
    for meanwhile is a StoppedAtStart at once."""
    if ray.is_initialized():  # inside a Ray job already (a sweep job on the cluster)
        return False
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no reporting from runs
    target = _resolved(address)
    if target is not None:
        _probe(address or "", target, timeout_s)
    # Actors' own output (the emulator's banner, per actor) stays in Ray's session logs; their
    # errors reach the driver as exceptions, in one line.
    kwargs: dict[str, Any] = {"logging_level": logging.WARNING, "log_to_driver": False}
    if target is None:
        kwargs.update(address="local", include_dashboard=False)
    else:
        kwargs["address"] = target
    _init_within(kwargs, address, timeout_s)
    return True


def _resolved(address: str | None) -> str | None:
    """The address ray.init is given: `auto` as Ray resolves it (RAY_ADDRESS, then the cluster
    the last `ray start` on this machine made, ray/_private/services.py), so that it can be
    probed; the others as they are."""
    if address != "auto":
        return address
    from ray._private.services import get_ray_address_from_environment

    try:
        found = get_ray_address_from_environment("auto", None)
    except ConnectionError:
        found = None
    if not found or found == "auto":
        raise ConnectError(
            "backend.address=auto: no Ray cluster runs on this machine (start one with "
            f"`ray start --head`, docs/cluster.md); valid: {VALID_ADDRESS}"
        )
    return found


def _host_port(target: str) -> tuple[str, int]:
    host, _, port = target.removeprefix("ray://").rpartition(":")
    return host.strip("[]"), int(port)


def _check_stop(address: str | None) -> None:
    from es_atari.core.signals import signal_name, stop_requested

    if (signum := stop_requested()) is not None:
        where = f"the Ray cluster at {address}" if address else "a local Ray"
        what = f"stopped by {signal_name(signum)} while connecting to {where} (nothing trained)"
        raise StoppedAtStart(signum, what)


def _probe(address: str, target: str, timeout_s: float) -> None:
    """A TCP connection to the address's host and port, tried until `timeout_s`: nothing
    there is then a line naming what was tried, not ray.init's retries (which wait on a dead
    port for as long as they are let)."""
    host, port = _host_port(target)
    end, why = time.monotonic() + timeout_s, "no answer"
    while (left := end - time.monotonic()) > 0:
        _check_stop(address)
        try:
            socket.create_connection((host, port), timeout=min(left, POLL_S * 10)).close()
            return
        except socket.gaierror as e:  # a name that does not resolve will not start to
            raise ConnectError(
                f"backend.address={address}: the host {host!r} is unknown ({e.strerror}); "
                f"valid: {VALID_ADDRESS}"
            ) from None
        except TimeoutError:
            why = "no answer"
        except OSError as e:
            why = (e.strerror or str(e)).lower()
        time.sleep(min(POLL_S * 5, max(0.0, end - time.monotonic())))
    named = f"{address} (resolved by Ray to {target})" if address != target else address
    raise ConnectError(
        f"backend.address={named}: nothing answered at {host}:{port} ({why}; tried for "
        f"{timeout_s:g} s, backend.connect_timeout_s); valid: the address `ray start --head` "
        f"printed, {VALID_ADDRESS}"
    )


def _init_within(kwargs: dict[str, Any], address: str | None, timeout_s: float) -> None:
    """ray.init(**kwargs) in a thread, waited for here at most `timeout_s`, looking for a stop
    meanwhile (ray.init blocks in its own retries, signals unanswered). One that ends late,
    after it was given up, is shut down by its thread."""
    from es_atari.core.signals import signal_handlers_kept

    done, release = threading.Event(), threading.Event()
    outcome: dict[str, Any] = {"abandoned": False}  # and "error": what ray.init raised
    saved = os.environ.pop("RAY_ADDRESS", None) if address not in (None, "auto") else None

    def init() -> None:
        try:
            ray.init(**kwargs)
        except BaseException as e:  # reported by the waiting thread
            outcome["error"] = e
        if outcome["abandoned"] and ray.is_initialized():
            ray.shutdown()
        # A local Ray's processes (its GCS, raylet) are killed when the thread that started
        # them ends (PR_SET_PDEATHSIG: ray/_private/services.py, start_ray_process): this one
        # lives until shutdown(), so that they end with this process, and not before
        kept = kwargs["address"] == "local" and ray.is_initialized()
        if kept:
            _starters.append(release)
        done.set()
        if kept:
            release.wait()

    end = time.monotonic() + timeout_s
    with signal_handlers_kept(), _quiet_thread_warning():
        thread = threading.Thread(target=init, name="ray-connect", daemon=True)
        thread.start()
        try:
            while not done.wait(POLL_S):
                _check_stop(address)
                if time.monotonic() > end:
                    raise _late(address, kwargs["address"], timeout_s)
        except BaseException:
            outcome["abandoned"] = True
            raise
        finally:
            if saved is not None:
                os.environ["RAY_ADDRESS"] = saved
    if (error := outcome.get("error")) is not None:
        if ray.is_initialized():
            shutdown()
        raise _refused(address, error) from None


def shutdown() -> None:
    """ray.shutdown(), then the thread that started a local Ray may end (see _init_within)."""
    ray.shutdown()
    while _starters:
        _starters.pop().set()


def _late(address: str | None, target: str, timeout_s: float) -> ConnectError:
    if address is None:
        return ConnectError(
            f"a local Ray did not start in {timeout_s:g} s (backend.connect_timeout_s)"
        )
    return ConnectError(
        f"backend.address={address}: {target} accepts connections but no Ray cluster answered "
        f"in {timeout_s:g} s (backend.connect_timeout_s; a port other than the head's GCS, or a "
        f"token the head does not take: docs/cluster.md); valid: {VALID_ADDRESS}"
    )


def _refused(address: str | None, error: BaseException) -> ConnectError:
    text = " ".join(f"{type(error).__name__}: {error}".split())[:300]
    hint = ""
    if "auth" in text.lower() or "token" in text.lower():
        hint = (
            " (the cluster uses token authentication: set RAY_AUTH_MODE=token and give this "
            "machine the head's ~/.ray/auth_token, docs/cluster.md)"
        )
    where = f"backend.address={address}" if address else "a local Ray"
    return ConnectError(f"{where}: ray.init failed: {text}{hint}")


@contextlib.contextmanager
def _quiet_thread_warning() -> Iterator[None]:
    """Ray says that it set no SIGTERM handler outside the main thread: the driver keeps its
    own (signal_handlers_kept), so the line would only mislead."""

    class Drop(logging.Filter):
        def filter(self, record: logging.LogRecord) -> bool:
            return "SIGTERM handler is not set" not in record.getMessage()

    logger, drop = logging.getLogger("ray"), Drop()
    handlers = [logger, *logger.handlers]
    for h in handlers:
        h.addFilter(drop)
    try:
        yield
    finally:
        for h in handlers:
            h.removeFilter(drop)

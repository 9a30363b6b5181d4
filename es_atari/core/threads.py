"""One thread per process, everywhere.

Workers are processes, one per core, so extra BLAS / OpenMP / torch / OpenCV threads would only
compete for the same cores; and identical thread counts keep every replica's arithmetic
identical. The environment variables must be set before numpy loads (es_atari/__init__.py sets
them for this process; `single_threaded_children` forces them for processes it starts); the
libraries' own switches are set by `pin_threads`, in every process that plays episodes.
"""

from __future__ import annotations

import os
import sys

THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def default_single_threaded() -> None:
    """For this process, unless the user chose otherwise (before numpy is imported)."""
    for name in THREAD_ENV:
        os.environ.setdefault(name, "1")


def single_threaded_children() -> None:
    """For processes started from here on (the pool's fork server and so its workers), before
    numpy loads in them."""
    os.environ.update({name: "1" for name in THREAD_ENV})


def pin_threads() -> None:
    """torch and OpenCV to one thread each in the calling process, if it has loaded them (a
    worker has, once its factory is unpickled: a MuJoCo worker loads neither)."""
    if (torch := sys.modules.get("torch")) is not None:
        torch.set_num_threads(1)
    if (cv2 := sys.modules.get("cv2")) is not None:
        cv2.setNumThreads(1)

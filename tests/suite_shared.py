"""Session values computed once for all the suite's xdist workers, not once on each.

``once_per_session(tmp_path_factory, key, produce)``: the first worker to ask calls ``produce()``
and pickles its value into the session's temporary folder that every worker shares (the parent of
each worker's own); the others wait on a lock and load it. Used for the plant's simulated records
that several modules' session fixtures share (seconds of CPU each). Without xdist, or where
``fcntl`` is missing (Windows), it simply calls ``produce()``. The value must be picklable, and a
test must not change it (each worker holds its own copy).
"""

from __future__ import annotations

import os
import pickle


def once_per_session(tmp_path_factory, key: str, produce):
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return produce()
    try:
        import fcntl
    except ImportError:
        return produce()
    shared = tmp_path_factory.getbasetemp().parent      # the session's, above every worker's own
    path = shared / f"once-{key}.pickle"
    with open(shared / f"once-{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if path.is_file():
            return pickle.loads(path.read_bytes())
        value = produce()
        tmp = path.with_suffix(".partial")
        tmp.write_bytes(pickle.dumps(value))
        tmp.replace(path)
        return value

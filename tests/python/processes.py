"""Processes for the tests that kill training runs: a training run in a process (group) of its
own, and what /proc tells of processes: state, parent and start time, descendants, whether one
still lives, its command line."""

import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import endoarch


@contextlib.contextmanager
def training_process(args, log_path):
    """``endoarch.cli.train *args`` in a new session (its process group is its pid), output to
    ``log_path``, with this checkout's endoarch; the group is SIGKILLed on leaving if it lives."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(endoarch.__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])}
    env.pop("RAY_ADDRESS", None)
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "endoarch.cli.train", *args], stdout=log,
                                stderr=subprocess.STDOUT, env=env, start_new_session=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def stat(pid):
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    f = text[text.rindex(")") + 2:].split()  # after "pid (comm) ": state ppid pgrp ... starttime
    return {"state": f[0], "ppid": int(f[1]), "pgrp": int(f[2]), "start": int(f[19])}


def descendants(root):
    stats = {int(d): stat(d) for d in os.listdir("/proc") if d.isdigit()}
    out, todo = {}, [root]
    while todo:
        parent = todo.pop()
        for pid, st in stats.items():
            if st is not None and st["ppid"] == parent and pid not in out:
                out[pid] = st
                todo.append(pid)
    return out


def alive(pid, start):
    st = stat(pid)  # a zombie is dead; another start time is a reused pid
    return st is not None and st["start"] == start and st["state"] not in "ZX"


def cmdline(pid):
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""

"""Processes seen through /proc, for the tests that kill training runs: a process's state,
parent and start time, its descendants, whether it still lives, its command line."""

import os
from pathlib import Path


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

"""``python -m pipeline.launch pipeline.<stage> ARGS...``: a stage run by the workflow's fork server.

Hands the job to the server named by ``SLIPSTUDY_FORK_SOCKET`` (:mod:`pipeline.forkserver`) and
exits with its status; with no server (unset, a cluster node, gone) runs the stage in this process,
exactly as ``python -m pipeline.<stage> ARGS...``. Imports nothing heavy itself.
"""
from __future__ import annotations

import json
import os
import socket
import sys


def _via_server(path: str, module: str, argv: list[str]) -> int | None:
    """The job's exit status from the server at ``path``; ``None`` when no server answers there."""
    from pipeline.forkserver import send_request

    conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        conn.connect(path)
    except OSError:
        conn.close()
        return None
    with conn:
        send_request(conn, {"module": module, "argv": argv, "cwd": os.getcwd(),
                            "env": dict(os.environ)}, [0, 1, 2])
        reply = b""
        while chunk := conn.recv(4096):
            reply += chunk
    if not reply:  # the server ended mid-job
        print(f"pipeline.launch: the fork server at {path} ended during {module}", file=sys.stderr)
        return 1
    out = json.loads(reply)
    print(f"forked job: {module} {out['cpu_s']:.3f} CPU s", file=sys.stderr)
    status = out["status"]
    return status if status >= 0 else 128 - status   # killed by a signal: the shell's convention


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0].startswith("-"):
        sys.exit("usage: python -m pipeline.launch pipeline.<stage> [arguments of the stage]")
    module, rest = argv[0], argv[1:]
    path = os.environ.get("SLIPSTUDY_FORK_SOCKET")
    status = _via_server(path, module, rest) if path else None
    if status is None:
        from pipeline.forkserver import run_module

        status = run_module(module, rest)
    sys.exit(status)


if __name__ == "__main__":
    main()

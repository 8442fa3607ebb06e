"""A stage server: one process that has imported numpy, pandas, SciPy, numba and matplotlib once,
forking a child for every ``python -m pipeline.<stage>`` of a local Snakemake run.

A stage process spends most of a small drive's time importing its libraries (0.3-1 s each, 15
stages a drive). With the server, a stage command still starts as ``python -m pipeline.<stage>``
(one rule per stage, its own log, exit code and outputs), but the package's ``__init__`` finds
the server's socket in ``SLIPSTUDY_STAGE_SERVER`` and hands it the command: its argument list,
working folder, environment and its stdin/stdout/stderr file descriptors. The server forks; the
child runs the stage module as ``__main__`` exactly as ``python -m`` would, with those streams and
that environment, and exits with the stage's exit code, which the server passes back to the waiting
command. Signals sent to the command (Snakemake stopping a job) are forwarded to the child.

The workflow (``rules/common.smk``) starts a server in ``onstart`` of local runs only; it stops by
itself when Snakemake's process ends. Without the variable, with ``SLIPSTUDY_STAGE_SERVER=off``, or
if the server cannot be reached, the command runs the stage itself as before (cluster jobs always
do). Outputs are the same either way; one difference: a rule's ``benchmarks/*.tsv`` times the
command (``s`` is the stage's wall time) but its CPU and memory columns count only the waiting
command, since the stage runs in the server's child.

Libraries that start threads when imported (Rerun's, OpenCV's) are not pre-imported: a forked child
would inherit their state without their threads.
"""
from __future__ import annotations

import json
import os
import select
import signal
import socket
import struct
import sys

ENV = "SLIPSTUDY_STAGE_SERVER"
#: imported once by the server (a stage imports the rest itself); none of them starts a thread
#: that the children would need (OpenBLAS re-creates its pool after a fork)
PRELOAD = ("numpy", "pandas", "scipy.signal", "scipy.interpolate", "scipy.optimize", "scipy.stats",
           "numba", "jsonschema", "yaml", "matplotlib", "matplotlib.figure", "matplotlib.pyplot",
           "matplotlib.backends.backend_agg")
#: thread counts the linear-algebra libraries read once, when they are imported (Snakemake sets them
#: to each job's ``threads``): the server imports with 1 (every stage rule has ``threads: 1``) and
#: serves only commands whose environment says the same; others run on their own (a different
#: thread count may change the last bits of a least-squares fit)
THREAD_VARS = ("OMP_NUM_THREADS", "GOTO_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
SERVER_THREADS = "1"
#: a file to append the children's total CPU time to when the server stops (measurements)
STATS_ENV = "SLIPSTUDY_STAGE_SERVER_STATS"
_LEN = struct.Struct("!I")
_INT = struct.Struct("!i")


# ----------------------------------------------------------------------------- client
def requested_module(cmdline: list[str]) -> str | None:
    """The module of a ``python [options] -m pipeline.<name> ...`` command line, else None."""
    for i, arg in enumerate(cmdline[1:-1], start=1):
        if arg == "-m":
            name = cmdline[i + 1]
            return name if name.startswith("pipeline.") and name != __name__ else None
        if not arg.startswith("-"):
            return None
    return None


def delegate_if_served() -> None:
    """Called while ``python -m pipeline.<x>`` imports the package: hand the command to the
    server if one is announced and reachable, and exit with the stage's exit code; else return
    (the stage then runs in this process)."""
    path = os.environ.get(ENV, "")
    if not path or path == "off" or not sys.argv or sys.argv[0] != "-m":
        return
    try:
        with open("/proc/self/cmdline", "rb") as fh:
            cmdline = [a.decode() for a in fh.read().split(b"\0") if a]
    except OSError:
        return
    module = requested_module(cmdline)
    if module is None:
        return
    try:
        conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        conn.connect(path)
    except OSError:
        return
    args = cmdline[cmdline.index(module) + 1:]
    header = json.dumps({"module": module, "argv": args, "cwd": os.getcwd(),
                         "env": dict(os.environ)}).encode()
    try:
        socket.send_fds(conn, [_LEN.pack(len(header))], [0, 1, 2])
        conn.sendall(header)
        pid = _INT.unpack(_recv_exact(conn, _INT.size))[0]
    except (OSError, ConnectionError):
        return                                   # nothing started: run the stage here
    if pid == 0:
        conn.close()
        return                                   # not served (another thread count): run it here

    def forward(signum, _frame):
        try:
            os.kill(pid, signum)
        except ProcessLookupError:
            pass

    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGQUIT):
        signal.signal(sig, forward)
    try:
        code = _INT.unpack(_recv_exact(conn, _INT.size))[0]
    except (OSError, ConnectionError):
        code = 1
    os._exit(128 - code if code < 0 else code)   # killed by signal n: 128 + n, as a shell reports


def _recv_exact(conn: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = conn.recv(n - len(data))
        if not chunk:
            raise ConnectionError("stage server closed the connection")
        data += chunk
    return data


# ----------------------------------------------------------------------------- server
def serve(path: str, parent_pid: int) -> None:
    """Listen on ``path`` until the process ``parent_pid`` ends; fork a child per command."""
    server_pid = os.getpid()
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(path)                          # bound first: commands queue while we import
    listener.listen(256)
    import importlib

    os.environ.setdefault("MPLBACKEND", "Agg")
    for name in THREAD_VARS:
        os.environ[name] = SERVER_THREADS
    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except Exception:                        # a stage importing it will report the problem
            pass
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)
    waiting: dict[int, socket.socket] = {}       # child pid -> its command's connection
    first_parent = os.getppid()
    try:
        while _alive(parent_pid) and (parent_pid != first_parent or os.getppid() == first_parent):
            ready, _, _ = select.select([listener, wake_r], [], [], 0.5)
            if wake_r in ready:
                os.read(wake_r, 4096)
            _reap(waiting)
            if listener in ready:
                try:
                    conn, _ = listener.accept()
                except OSError:
                    continue
                pid = _start(conn, listener, (wake_r, wake_w), waiting)
                if pid is None:
                    conn.close()
                else:
                    waiting[pid] = conn
    finally:
        if os.getpid() == server_pid:
            listener.close()
            _reap(waiting)
            stats = os.environ.get(STATS_ENV)
            if stats:                            # measurements (make scale): the stages' CPU time
                with open(stats, "a", encoding="utf-8") as fh:
                    fh.write(json.dumps(USAGE) + "\n")
            try:
                os.unlink(path)
                os.rmdir(os.path.dirname(path))
            except OSError:
                pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


#: CPU seconds (user + system) and count of the children reaped so far
USAGE = {"stages": 0, "cpu_s": 0.0}


def _reap(waiting: dict[int, socket.socket]) -> None:
    while waiting:
        try:
            pid, status, usage = os.wait4(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        USAGE["stages"] += 1
        USAGE["cpu_s"] += usage.ru_utime + usage.ru_stime
        conn = waiting.pop(pid, None)
        if conn is not None:
            try:
                conn.sendall(_INT.pack(os.waitstatus_to_exitcode(status)))
            except OSError:
                pass
            conn.close()


def _start(conn: socket.socket, listener: socket.socket, wake: tuple[int, int],
           waiting: dict[int, socket.socket]) -> int | None:
    """Read one command and fork its child; the child never returns from here."""
    try:
        conn.settimeout(10)
        msg, fds, _, _ = socket.recv_fds(conn, _LEN.size, 3)
        if len(msg) != _LEN.size or len(fds) != 3:
            raise ConnectionError("malformed request")
        request = json.loads(_recv_exact(conn, _LEN.unpack(msg)[0]))
        conn.settimeout(None)
    except (OSError, ConnectionError, ValueError):
        return None
    if any(request["env"].get(v) != os.environ[v] for v in THREAD_VARS):
        for fd in fds:
            os.close(fd)
        try:
            conn.sendall(_INT.pack(0))
        except OSError:
            pass
        return None
    pid = os.fork()
    if pid:
        for fd in fds:
            os.close(fd)
        try:
            conn.sendall(_INT.pack(pid))
        except OSError:
            pass
        return pid
    # --- the child: become the stage process
    listener.close()
    signal.set_wakeup_fd(-1)
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    for fd in wake:
        os.close(fd)
    conn.close()
    for other in waiting.values():               # other commands' connections are not ours
        other.close()
    for target, fd in enumerate(fds):
        os.dup2(fd, target)
        os.close(fd)
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    import runpy
    import tempfile

    tempfile.tempdir = None                      # found again from the command's TMPDIR

    sys.argv = [request["module"], *request["argv"]]
    try:
        runpy.run_module(request["module"], run_name="__main__", alter_sys=True)
    except SystemExit:
        raise
    except BaseException:
        import traceback

        traceback.print_exc()
        sys.exit(1)
    sys.exit(0)


def start(parent_pid: int) -> str:
    """Start a server for the process ``parent_pid`` (Snakemake); return its socket path.

    Returns at once: the socket exists when this returns, commands wait there while the server
    imports.
    """
    import subprocess
    import tempfile
    import time

    folder = tempfile.mkdtemp(prefix="slipstudy-stages-")
    path = os.path.join(folder, "socket")
    subprocess.Popen([sys.executable, "-m", __name__, "--socket", path, "--parent", str(parent_pid)],
                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                     close_fds=True)
    deadline = time.monotonic() + 30
    while not os.path.exists(path) and time.monotonic() < deadline:
        time.sleep(0.01)
    return path


def main(argv: list[str] | None = None) -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--socket", required=True, help="unix socket path to listen on")
    parser.add_argument("--parent", type=int, required=True, help="stop when this process ends")
    args = parser.parse_args(argv)
    serve(args.socket, args.parent)


if __name__ == "__main__":
    main()

"""A fork server for local runs: the stages' heavy modules imported once, one forked child per job.

Most of a per-drive job's CPU is its process importing numpy, pandas, scipy, numba, cv2 and
matplotlib (``make scale``'s drives: about 20 of a drive's 28 job CPU seconds). With
``fork_server: true`` in the config, the workflow (``rules/common.smk``, ``onstart``) starts
:func:`serve` in a private temporary folder; every rule's command is then
``python -m pipeline.launch pipeline.<stage> ...`` (:mod:`pipeline.launch`), which hands its
arguments, working folder, environment and standard streams (the descriptors themselves, passed
with ``SCM_RIGHTS``) to the server and exits with the job's exit status. The server forks a
supervisor per job that forks the job and reports its status and CPU time
(``os.wait4``); the job runs the stage module as ``__main__`` exactly as ``python -m`` would.

Without a server (off in the config, a cluster node, the server gone) the launcher runs the stage
in its own process: the same results.

CPU accounting: the forked jobs are the server's descendants, not the launcher's, so a rule's
``benchmark:`` file (the launcher's process tree) does not hold their CPU. The server reaps every
supervisor and the workflow waits for the server (``onsuccess``/``onerror``), so the jobs' CPU is
in the CPU of the ``snakemake`` process's children that ``make scale`` measures
(``pipeline.bench_scale``); each job's own CPU seconds are also the last line of its log
(``forked job: ... CPU s``).
"""
from __future__ import annotations

import json
import os
import signal
import socket
import struct
import sys

#: environment variable naming the server's socket (set by the workflow for its jobs)
SOCKET_ENV = "SLIPSTUDY_FORK_SOCKET"
#: modules every stage imports one way or another (imported once by the server); each starts no
#: thread (a thread does not survive the fork: rerun, whose import starts a tokio runtime, is not here).
#: matplotlib.figure + its Agg backend cost each plots job 0.27 CPU s, av each video job 0.09.
PRELOAD = (
    "numpy", "pandas", "yaml", "scipy.signal", "scipy.interpolate", "scipy.optimize",
    "scipy.ndimage", "scipy.spatial", "scipy.stats", "numba", "cv2", "matplotlib", "PIL",
    "matplotlib.figure", "matplotlib.backends.backend_agg", "av",
)
_HEADER = struct.Struct("!Q")
_POLL_S = 1.0      # how often the server checks that its parent (the workflow) is still there


def _recv_exact(conn: socket.socket, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        chunk = conn.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("the launcher closed the connection mid-request")
        buf += chunk
    return bytes(buf)


def send_request(conn: socket.socket, request: dict, fds: list[int]) -> None:
    """Send a job ``request`` (``module``, ``argv``, ``cwd``, ``env``) and the descriptors ``fds``."""
    body = json.dumps(request).encode()
    socket.send_fds(conn, [_HEADER.pack(len(body))], fds)
    conn.sendall(body)


def recv_request(conn: socket.socket) -> tuple[dict, list[int]]:
    """The counterpart of :func:`send_request`."""
    head, fds, _, _ = socket.recv_fds(conn, _HEADER.size, 3)
    if len(head) < _HEADER.size:
        head += _recv_exact(conn, _HEADER.size - len(head))
    (n,) = _HEADER.unpack(head)
    return json.loads(_recv_exact(conn, n)), fds


def run_module(module: str, argv: list[str]) -> int:
    """Run ``module`` as ``__main__`` with ``argv`` (``python -m module argv...``); its exit status."""
    import runpy
    import traceback

    sys.argv = [module, *argv]
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
        return 0
    except SystemExit as exc:
        if exc.code is None or isinstance(exc.code, int):
            return exc.code or 0
        print(exc.code, file=sys.stderr)
        return 1
    except BaseException:  # what python -m would do: the traceback, status 1
        traceback.print_exc()
        return 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()


def _job(request: dict, fds: list[int]) -> None:
    """In the forked job: take the launcher's streams, folder and environment, run the stage."""
    for target, fd in enumerate(fds):
        os.dup2(fd, target)
        os.close(fd)
    # the interpreter's text streams were opened on the server's descriptors 0-2: reopen them
    sys.stdin = open(0, closefd=False)
    sys.stdout = open(1, "w", closefd=False)
    sys.stderr = open(2, "w", closefd=False)
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    # the module search path python -m would have: the folder, then PYTHONPATH, then the rest
    extra = [p for p in request["env"].get("PYTHONPATH", "").split(os.pathsep) if p]
    sys.path[:] = [request["cwd"], *extra, *(p for p in sys.path[1:] if p not in extra)]
    os._exit(run_module(request["module"], request["argv"]))


def _supervise(conn: socket.socket, listener: socket.socket) -> None:
    """In the forked supervisor: fork the job, wait for it, send its status and CPU seconds."""
    listener.close()
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    code = 1
    try:
        request, fds = recv_request(conn)
        pid = os.fork()
        if pid == 0:
            conn.close()
            _job(request, fds)
        for fd in fds:
            os.close(fd)
        _, status, usage = os.wait4(pid, 0)
        conn.sendall(json.dumps({"status": os.waitstatus_to_exitcode(status),
                                 "cpu_s": usage.ru_utime + usage.ru_stime}).encode())
        code = 0
    finally:
        conn.close()
        os._exit(code)


def _reap(block: bool = False) -> None:
    while True:
        try:
            pid, _ = os.waitpid(-1, 0 if block else os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


def load_kernels() -> int:
    """Load every compiled kernel of the kernel modules (:data:`pipeline.kernel_cache.KERNEL_SOURCES`)
    that numba's on-disk cache holds for this machine (the signatures its index lists; a stale or
    missing cache holds none), so that forked jobs find them loaded: each job that runs a model or the
    sub-pixel tracker loaded them itself, 0.5-0.9 s a job. The number of kernel signatures loaded.
    Only entries whose key is the one numba would look up now (this machine, this source) are
    loaded, so nothing is compiled here; an entry whose compiled code needs a module this process
    cannot import (a test's right-hand side, cached when the tests ran the shared RK4 loop with it) is
    skipped.

    Uses numba's cache index (``Dispatcher._cache._cache_file._load_index``): not public API, pinned
    with numba in the lock and checked by tests/test_kernel_cache.py."""
    import importlib

    from numba.core.registry import CPUDispatcher

    from pipeline.kernel_cache import KERNEL_SOURCES   # here: it imports numba, the launcher must not

    loaded = 0
    for source in KERNEL_SOURCES:
        name = "pipeline." + source.removesuffix(".py").replace("/", ".")
        for obj in vars(importlib.import_module(name)).values():
            cache = getattr(obj, "_cache", None)
            if not isinstance(obj, CPUDispatcher) or not hasattr(cache, "_cache_file"):
                continue
            codegen = obj.targetctx.codegen()
            for key in cache._cache_file._load_index():
                sig = key[0]
                # this machine's and this source's entry (the key numba would look up now): compile()
                # then loads it from the cache, as the job's first call would
                if key != cache._index_key(sig, codegen) or sig in obj.overloads:
                    continue
                try:
                    obj.compile(sig)
                except ImportError:
                    # an entry compiled for a function this process cannot import (a test's own
                    # right-hand side passed to the shared RK4 loop, cached beside the pipeline's)
                    continue
                loaded += 1
    return loaded


def serve(path: str, *, preload: tuple[str, ...] = PRELOAD, parent_pid: int | None = None) -> None:
    """Import ``preload``, listen on the Unix socket ``path``, fork a supervisor per connection.

    Ends (waiting for every job, then removing the socket) on SIGTERM or when the process
    ``parent_pid`` (the workflow) is gone.
    """
    import importlib

    for name in preload:
        importlib.import_module(name)
    try:
        load_kernels()
    except Exception as exc:   # numba's cache internals moved: each job loads its kernels itself, as before
        print(f"fork server: the compiled kernels are not preloaded ({type(exc).__name__}: {exc}); "
              "each job loads its own", file=sys.stderr, flush=True)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(path)
    listener.listen(64)
    listener.settimeout(_POLL_S)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    print(f"fork server ready on {path}", flush=True)
    try:
        while not stop and (parent_pid is None or os.getppid() == parent_pid):
            try:
                conn, _ = listener.accept()
            except (socket.timeout, InterruptedError):
                _reap()
                continue
            conn.settimeout(None)
            if os.fork() == 0:
                _supervise(conn, listener)
            conn.close()
            _reap()
    finally:
        listener.close()
        os.unlink(path)
        try:  # the private folder too, when the workflow died without stopping the server
            os.rmdir(os.path.dirname(path))
        except OSError:
            pass
        _reap(block=True)


def start(python: str = sys.executable) -> tuple["subprocess.Popen", str]:
    """Start a server in a private temporary folder (mode 0700); ``(process, socket path)`` once it
    listens. Stop it with :func:`stop`."""
    import subprocess
    import tempfile   # here, not at the top: every job's launcher imports this module

    folder = tempfile.mkdtemp(prefix="slipstudy-fork-")
    path = os.path.join(folder, "socket")
    proc = subprocess.Popen([python, "-m", "pipeline.forkserver", "--socket", path,
                             "--parent-pid", str(os.getpid())], stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if not line.startswith("fork server ready"):
        proc.kill()
        proc.wait()
        os.rmdir(folder) if os.path.isdir(folder) and not os.listdir(folder) else None
        raise RuntimeError(f"the fork server did not start (exit {proc.poll()}): {line!r}")
    return proc, path


def stop(proc, path: str) -> None:
    """End the server started by :func:`start` (it waits for its jobs) and remove its folder."""
    import shutil

    if proc.poll() is None:
        proc.terminate()
    proc.wait()
    proc.stdout.close()
    shutil.rmtree(os.path.dirname(path), ignore_errors=True)


def main(argv: list[str] | None = None) -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--socket", required=True)
    parser.add_argument("--parent-pid", type=int)
    args = parser.parse_args(argv)
    serve(args.socket, parent_pid=args.parent_pid)


if __name__ == "__main__":
    main()

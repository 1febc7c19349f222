"""Parent side of the homework worker: start it, send it calls, read its answers.

The student's code runs only in the child (`compare.homework.sandbox.child.worker`), inside the
bubblewrap sandbox of `compare.homework.sandbox.bubblewrap` unless ``sandbox=False``; one child
serves all the checks of a folder. Each request has a timeout; a child that times out or dies
(memory limit, segfault) is killed and a new one is started for the next request, so one bad call
costs one failed line, not the whole report card.

Arguments of a call are given as Python values and wrapped here:

* an ndarray goes by `.npz` (``Arr``-like; pass a plain ndarray);
* a scipy sparse matrix arrives in the child as a ``scipy.sparse.csr_matrix`` (the course's
  type: ``*`` is the matrix product there);
* `Item` marks a per-item argument of a batched ("map") call;
* `Stash` names a value the child kept from an earlier call (``keep=``);
* ints, floats, strings and None go inline.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from native.schema.npz_reader import NpzError, ReadLimits, read_npz

from . import bubblewrap as sandbox
from . import where
from .child import protocol
from .specs import Item as Item
from .specs import Stash as Stash
from .specs import spec as _spec

DEFAULT_TIMEOUT = 120.0
"""Seconds one request may take (a dense ``pinv`` of the course's 2d_linear takes tens)."""

DEFAULT_MEMORY_LIMIT = 8 * 2**30
"""Address-space limit of the child [bytes]: the course's template allocates a dense
107k x 2.2k ``A`` (1.9 GB) before converting it to CSR, and BLAS threads reserve more."""

STARTUP_TIMEOUT = 60.0
"""Seconds the child may take to import numpy, scipy and matplotlib and answer ``hello``."""

LOG_TAIL = 400
"""Characters of the child's output shown when it dies."""

MAX_TEXT = 500
"""Characters of an error or location string taken from a reply."""

REPLY_LIMITS = ReadLimits(max_array_bytes=2**30, max_total_bytes=2 * 2**30, max_members=4096)
"""What the grader reads of the arrays a reply names: a course ``A`` of 10**6 rows travels
as ~50 MB of triplets; more than this is refused before it is inflated."""


@dataclass(frozen=True)
class CallOutcome:
    """What one request to the child produced."""

    ok: bool
    """The call returned normally."""
    value: Any = None
    """The decoded return value (see `protocol.decode`), None on failure."""
    types: Any = None
    """Type names of the returned value, nested like it."""
    error: str | None = None
    """Last line of the exception (or the timeout / crash) on failure."""
    where: str | None = None
    """``file.py:line in function`` of the innermost student frame of the failure."""
    item: int | None = None
    """For a map call that failed: the item index."""
    seconds: float = float("nan")
    """Time inside the child's call (excluding transfer)."""
    mutated: tuple[int, ...] = ()
    """Positions of array arguments the call changed in place."""
    stand_ins_used: tuple[str, ...] = ()
    """Stand-in attributes the call used (``tyro.cli``)."""
    shim_calls: tuple[str, ...] = ()
    """How the call used the ``sparseqr.rz`` shim, if it did."""
    extra: Mapping[str, Any] = field(default_factory=dict)
    """Other reply fields (``notes``, ``stage`` of the Gauss-Newton loop, ``functions``)."""
    timed_out: bool = False
    """The child was killed after the timeout."""
    crashed: bool = False
    """The child died during the call."""


class WorkerError(RuntimeError):
    """The child could not be started at all (one line)."""


class Worker:
    """One child process serving a student folder; a context manager.

    Parameters
    ----------
    folder : Path
        The student's folder (``linear.py``, ``solvers.py``, ``nonlinear.py``, ``utils.py``).
    timeout : float
        Default seconds per request.
    memory_limit : int
        Memory of the submission [bytes]: ``RLIMIT_AS`` of each of its processes, and the
        bound on their summed resident memory that the grader enforces; 0 for none.
    sandbox : bool
        Run the child in the bubblewrap sandbox (`compare.homework.sandbox.bubblewrap`); False runs
        it with the grader's privileges.
    """

    def __init__(
        self,
        folder: Path,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        memory_limit: int = DEFAULT_MEMORY_LIMIT,
        sandbox: bool = True,
    ) -> None:
        self.folder = Path(folder).resolve()
        self.timeout = timeout
        self.memory_limit = memory_limit
        self.sandboxed = sandbox
        self._ids = itertools.count()
        self._proc: subprocess.Popen[bytes] | None = None
        self._scratch, self._lock = _make_scratch(sandbox)
        self._tmp = self._scratch.work
        self.restarts = 0
        """Children started after the first (timeouts, crashes)."""
        self.supplied: dict[str, str] = {}
        """Stand-in modules supplied so far: name -> importing file."""
        self.files: tuple[str, ...] = ()
        """Course modules present in the folder (from the child's ``hello``)."""
        self.python_version = ""
        """Python version of the child."""
        self.numpy_version = ""
        """numpy version of the child."""
        self.versions: dict[str, str] = {}
        """Versions of other packages in the child (scipy, sparseqr)."""
        self.shim_calls: dict[str, None] = {}
        """Every distinct way the student's code called the ``sparseqr.rz`` shim."""
        self.stand_ins_used: dict[str, None] = {}
        """Stand-in attributes any call used."""
        self.student_seconds = 0.0
        """Seconds the child spent in calls of the student's code so far (each reply's
        ``seconds``; the whole wait for a call that timed out, crashed or sent none)."""

    # -- lifetime -----------------------------------------------------------------------

    def __enter__(self) -> Worker:
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _command(self) -> tuple[list[str], dict[str, str] | None]:
        """The child's command line and environment (None: bwrap's ``--setenv`` sets it)."""
        memory = str(int(self.memory_limit))
        if self.sandboxed:
            args = [str(sandbox.STUDENT), str(sandbox.SCRATCH), memory]
            args += ["--inbox", str(sandbox.INBOX), "--nproc", str(sandbox.MAX_PROCESSES)]
            if os.geteuid() == 0:
                args += ["--uid", str(self._scratch.uid)]
            command = sandbox.sandbox_command(sandbox.CHILD_DIR, self.folder, self._scratch, args)
            return command, None
        env = dict(os.environ)
        env["MPLBACKEND"] = "Agg"
        env["PYTHONBREAKPOINT"] = "0"
        env.pop("DISPLAY", None)
        env["PYTHONDONTWRITEBYTECODE"] = "1"  # never leave __pycache__ in the student's folder
        worker = str(sandbox.CHILD_DIR / "worker.py")
        args = [str(self.folder), str(self._tmp), memory, "--inbox", str(self._scratch.inbox)]
        return [sys.executable, worker, *args], env

    def start(self) -> None:
        """Start the child and wait for its ``hello``."""
        command, env = self._command()
        try:
            # bwrap's own complaints (a bind that fails) go to a file the sandbox cannot see
            with open(self._scratch.root / "sandbox.log", "ab") as errors:
                self._proc = subprocess.Popen(
                    command,
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    stderr=errors,
                    env=env,
                    cwd=self._tmp,
                    start_new_session=True,
                )
        except (OSError, sandbox.SandboxError) as exc:
            self.close()
            raise WorkerError(f"the worker process did not start: {exc}") from None
        hello = self._request({"op": "hello"}, timeout=STARTUP_TIMEOUT)
        if not hello.ok:
            self.close()
            raise WorkerError(f"the worker process did not start: {hello.error}")
        self.files = tuple(hello.extra.get("files", ()))
        self.python_version = str(hello.extra.get("python", ""))
        self.numpy_version = str(hello.extra.get("numpy", ""))
        self.versions = {k: str(v) for k, v in hello.extra.get("versions", {}).items()}

    def close(self) -> None:
        """Stop the child (and every process it left), remove the scratch folder."""
        self._stop()
        shutil.rmtree(self._scratch.root, ignore_errors=True)
        if self._lock >= 0:
            os.close(self._lock)
            self._lock = -1

    def _stop(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if proc.poll() is None:
            try:
                proc.stdin.write(protocol.dumps({"op": "quit"}))  # type: ignore[union-attr]
                proc.stdin.flush()  # type: ignore[union-attr]
                proc.wait(timeout=2)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self._kill(proc)  # whatever is left: children the student's code started
        for stream in (proc.stdin, proc.stdout):
            if stream is not None:
                stream.close()

    @staticmethod
    def _kill(proc: subprocess.Popen[bytes]) -> None:
        """SIGKILL the child's whole process tree (in the sandbox that includes the PID
        namespace's init, whose death makes the kernel kill the rest), then reap it."""
        tree = sandbox.process_tree(proc.pid) if proc.poll() is None else []
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        for pid in tree:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5.0
        while tree and time.monotonic() < deadline:
            tree = [pid for pid in tree if os.path.exists(f"/proc/{pid}")]
            if tree:
                time.sleep(0.01)

    # -- requests -----------------------------------------------------------------------

    def _log_tail(self) -> str:
        text = sandbox.read_tail(self._tmp / "student_output.log", LOG_TAIL)
        return " ".join(text.decode(errors="replace").split())

    def _request(
        self,
        msg: dict[str, Any],
        *,
        arrays: Mapping[str, np.ndarray] | None = None,
        timeout: float | None = None,
    ) -> CallOutcome:
        start = time.perf_counter()
        outcome = self._exchange(msg, arrays, timeout)
        if msg.get("op") in ("call", "gauss_newton", "script", "import"):
            waited = time.perf_counter() - start
            inside = outcome.seconds if math.isfinite(outcome.seconds) else waited
            self.student_seconds += min(inside, waited)
        return outcome

    def _exchange(
        self,
        msg: dict[str, Any],
        arrays: Mapping[str, np.ndarray] | None,
        timeout: float | None,
    ) -> CallOutcome:
        if self._proc is None or self._proc.poll() is not None:
            if self._proc is not None:
                code = self._proc.wait()
                self._stop()
                if msg.get("op") == "hello":  # died while starting (bwrap refused, say)
                    return CallOutcome(False, error=self._death(code), crashed=True)
            if msg.get("op") != "hello":
                self.restarts += 1
                self.start()
        proc = self._proc
        assert proc is not None
        assert proc.stdin is not None
        assert proc.stdout is not None
        msg = dict(msg, id=next(self._ids))
        in_path = None
        if arrays:
            in_path = self._scratch.inbox / f"in_{msg['id']}.npz"  # the child cannot write here
            np.savez(in_path, **arrays)
            msg["inputs"] = in_path.name
        limit = self.timeout if timeout is None else timeout
        try:
            proc.stdin.write(protocol.dumps(msg))
            proc.stdin.flush()
            line = self._read_line(proc, limit)
        except TimeoutError:
            where = self._stopped_at(proc)
            self._kill(proc)
            self._stop()
            return self._sourced(
                CallOutcome(
                    False, error=f"timed out after {limit:g} s", where=where, timed_out=True
                )
            )
        except _OverMemory as exc:
            where = self._stopped_at(proc)
            self._kill(proc)
            self._stop()
            return self._sourced(CallOutcome(False, error=str(exc), where=where, crashed=True))
        except protocol.ProtocolError as exc:
            self._kill(proc)
            self._stop()
            return CallOutcome(False, error=str(exc), crashed=True)
        except (BrokenPipeError, EOFError):
            code = proc.wait()
            self._stop()
            return CallOutcome(False, error=self._death(code), crashed=True)
        finally:
            if in_path is not None:
                in_path.unlink(missing_ok=True)
        try:
            reply = protocol.loads(line)
            protocol.check_tree(reply)
            self.supplied.update(_text_dict(reply.pop("supplied", {})))
            return self._sourced(self._outcome(reply))
        except (protocol.ProtocolError, NpzError, KeyError, TypeError, ValueError) as exc:
            # The student's code can write to the protocol pipe: after a reply that is not
            # the worker's, nothing later on the stream can be trusted either.
            self._kill(proc)
            self._stop()
            return CallOutcome(
                False, error=f"unusable reply from the worker: {_short(exc)}", crashed=True
            )

    def _stopped_at(self, proc: subprocess.Popen[bytes]) -> str | None:
        """Where the student's code is right now (`where.stopped_at`)."""
        pid = where.worker_pid(proc, self.sandboxed)
        at = None if pid is None else where.stopped_at(pid, self._tmp, self.folder)
        return where.loop_header(self.folder, at)

    def _sourced(self, outcome: CallOutcome) -> CallOutcome:
        """``outcome`` with the student's source line at ``where`` in ``extra['source']``."""
        source = where.source_line(self.folder, outcome.where)
        if source is None:
            return outcome
        return replace(outcome, extra={**outcome.extra, "source": _short(source)})

    def _death(self, code: int) -> str:
        if code < 0:
            name = signal.Signals(-code).name
            text = f"the worker process died ({name})"
            if -code in (signal.SIGKILL, signal.SIGSEGV, signal.SIGABRT):
                text += f"; memory limit {self.memory_limit / 2**30:.3g} GiB?"
        else:
            text = f"the worker process exited with status {code}"
        tail = self._log_tail()
        if not tail:
            raw = sandbox.read_tail(self._scratch.root / "sandbox.log", LOG_TAIL)
            tail = " ".join(raw.decode(errors="replace").split())
        return f"{text}; last output: {tail}" if tail else text

    def _read_line(self, proc: subprocess.Popen[bytes], limit: float) -> bytes:
        """One reply line, at most `protocol.MAX_REPLY_BYTES`; while waiting, the summed
        resident memory of the child's process tree is held under the memory limit."""
        stdout = proc.stdout
        assert stdout is not None
        deadline = time.monotonic() + limit
        fd = stdout.fileno()
        chunks: list[bytes] = []
        size = 0
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError
            ready, _, _ = select.select([fd], [], [], min(remaining, sandbox.POLL_SECONDS))
            if not ready:
                self._check_memory(proc)
                continue
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                raise EOFError
            chunks.append(chunk)
            size += len(chunk)
            if size > protocol.MAX_REPLY_BYTES:
                raise protocol.ProtocolError(
                    f"the reply was over {protocol.MAX_REPLY_BYTES / 2**20:g} MiB; refused unread"
                )
            if chunk.endswith(b"\n"):
                return b"".join(chunks)

    def _check_memory(self, proc: subprocess.Popen[bytes]) -> None:
        if self.memory_limit <= 0:
            return
        used = sandbox.tree_rss(proc.pid)
        if used > self.memory_limit:
            raise _OverMemory(
                f"the submission's processes held {used / 2**30:.3g} GiB together, over the "
                f"memory limit of {self.memory_limit / 2**30:.3g} GiB; killed"
            )

    def _read_outputs(self, name: Any) -> dict[str, np.ndarray]:
        """The arrays of a reply, from a plain file the child wrote in its scratch folder."""
        if not isinstance(name, str) or Path(name).name != name or not name.endswith(".npz"):
            raise protocol.ProtocolError(f"reply names an output file {str(name)[:80]!r}")
        path = self._tmp / name
        try:
            return read_npz(path, limits=REPLY_LIMITS, follow_symlinks=False)
        finally:
            path.unlink(missing_ok=True)

    def _outcome(self, reply: dict[str, Any]) -> CallOutcome:
        value = types = None
        out_name = reply.pop("outputs", None)
        arrays = {} if out_name is None else self._read_outputs(out_name)
        if reply.get("ok") and "value" in reply:
            meta = reply.pop("value")
            value = protocol.decode(meta, arrays)
            types = reply.pop("item_type", None) or protocol.types_of(meta)
        elif out_name is not None:
            value = arrays
        error = reply.pop("error", None)
        error = None if error is None else _short(error)
        if reply.pop("memory", False):
            error = f"{error} (memory limit {self.memory_limit / 2**30:.3g} GiB)"
        self.shim_calls.update(dict.fromkeys(reply.get("shim_calls", ())))
        self.stand_ins_used.update(dict.fromkeys(reply.get("stand_ins_used", ())))
        known = {"id", "ok", "where", "item", "seconds", "mutated", "stand_ins_used", "shim_calls"}
        return CallOutcome(
            ok=bool(reply.get("ok")) and error is None,
            value=value,
            types=types,
            error=error,
            where=None if reply.get("where") is None else _short(reply["where"]),
            item=reply.get("item"),
            seconds=float(reply.get("seconds", float("nan"))),
            mutated=tuple(reply.get("mutated", ())),
            stand_ins_used=tuple(reply.get("stand_ins_used", ())),
            shim_calls=tuple(reply.get("shim_calls", ())),
            extra={k: v for k, v in reply.items() if k not in known},
        )

    # -- public calls -----------------------------------------------------------------

    def import_module(
        self, module: str, functions: Sequence[str] = (), *, fresh: bool = False
    ) -> CallOutcome:
        """Import a student module; ``extra['functions']`` describes each named function
        (None when absent): file, signature, globals it reads (`introspect.global_references`)."""
        return self._request(
            {"op": "import", "module": module, "functions": list(functions), "fresh": fresh}
        )

    def call(
        self,
        module: str,
        function: str,
        *args: Any,
        map: int | None = None,
        fresh: bool = False,
        keep: str | None = None,
        timeout: float | None = None,
        trace: bool = False,
        supply: Mapping[str, Any] | None = None,
        substitute: Sequence[str] = (),
        **kwargs: Any,
    ) -> CallOutcome:
        """Call ``module.function(*args, **kwargs)`` in the child.

        With ``map=K`` the function is called K times, `Item` arguments taking their k-th
        value, and the K (numeric, equally shaped) results come back stacked, shape (K, ...).
        ``fresh`` re-imports the student's modules first; ``keep`` stashes the returned value
        in the child under that name (see `Stash`); ``trace`` records the student functions
        the call runs (``extra['calls']``, `compare.homework.sandbox.child.trace`); ``supply`` puts
        values into the function's module globals for the call
        (`compare.homework.checks.script_globals`); ``substitute`` names course functions
        whose reference versions (`compare.homework.sandbox.child.course`) replace the
        student's in those globals for the call (`compare.homework.checks.substitution`).
        """
        arrays: dict[str, np.ndarray] = {}
        specs = [_spec(a, arrays, f"a{i}") for i, a in enumerate(args)]
        kw = {k: _spec(v, arrays, f"k_{k}") for k, v in kwargs.items()}
        msg = {
            "op": "call",
            "module": module,
            "function": function,
            "args": specs,
            "kwargs": kw,
            "map": map,
            "fresh": fresh,
            "keep": keep,
            "trace": trace,
            "supply": {k: _spec(v, arrays, f"g_{k}") for k, v in (supply or {}).items()},
            "substitute": list(substitute),
        }
        return self._request(msg, arrays=arrays, timeout=timeout)

    def gauss_newton(
        self,
        arrays: Mapping[str, np.ndarray],
        n_poses: int,
        n_landmarks: int,
        method: str,
        iterations: int,
        *,
        timeout: float | None = None,
        supply: Mapping[str, Any] | None = None,
        substitute: Sequence[str] = (),
    ) -> CallOutcome:
        """Run the course's Gauss-Newton loop with the student's functions (see
        `worker.Worker.op_gauss_newton`); ``value['states']`` has shape (iterations+1, N).
        ``supply``: values put into ``nonlinear``'s globals for the loop; ``substitute``:
        course functions replaced by their references there (as in `call`)."""
        inputs = dict(arrays)
        msg = {
            "op": "gauss_newton",
            "n_poses": int(n_poses),
            "n_landmarks": int(n_landmarks),
            "method": method,
            "iterations": int(iterations),
            "fresh": True,
            "supply": {k: _spec(v, inputs, f"g_{k}") for k, v in (supply or {}).items()},
            "substitute": list(substitute),
        }
        return self._request(msg, arrays=inputs, timeout=timeout)

    def script(
        self,
        module: str,
        data: Mapping[str, np.ndarray],
        n_poses: int,
        n_landmarks: int,
        method: str | list[str] | None,
        *,
        timeout: float | None = None,
    ) -> CallOutcome:
        """Run the student's ``module``.py as a script (``__main__``) on a data file holding
        ``data`` (the course's keys) with ``method`` (None: the script's default; a list:
        all in one run); `worker.Worker.op_script`. ``value['x']``: the final state, (N,)
        (for a list, one per method, (K, N)); ``extra`` holds ``captured``, ``argv``,
        ``method_choices``, ``has_method``, ``many_methods``, ``notes``, ``solve_shapes``,
        ``calls``."""
        msg: dict[str, Any] = {"op": "script", "module": module, "method": method}
        msg.update(n_poses=int(n_poses), n_landmarks=int(n_landmarks))
        return self._request(msg, arrays=dict(data), timeout=timeout)

    def drop(self, *names: str) -> None:
        """Forget stashed values in the child."""
        if self._proc is not None and self._proc.poll() is None:
            self._request({"op": "drop", "names": list(names)})


class _OverMemory(Exception):
    """The submission's processes together passed the memory limit."""


def _make_scratch(sandboxed: bool) -> tuple[sandbox.Scratch, int]:
    try:
        return sandbox.make_scratch(sandboxed)
    except OSError as exc:
        raise WorkerError(f"cannot create a scratch folder: {exc}") from None


def _short(value: Any) -> str:
    """A reply's text, bounded (`MAX_TEXT`) and on one line."""
    text = " ".join(str(value)[: MAX_TEXT * 2].split())
    return text if len(text) <= MAX_TEXT else text[: MAX_TEXT - 3] + "..."


def _text_dict(value: Any) -> dict[str, str]:
    if not isinstance(value, dict):
        return {}
    return {_short(k): _short(v) for k, v in value.items()}

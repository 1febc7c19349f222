"""The child process that runs a student's course files (`compare.homework.sandbox.child.worker`).

Started by `compare.homework.sandbox.runner.Worker`, never imported by the parent. It

* keeps the protocol pipes on private descriptors and points fds 0/1/2 at ``/dev/null`` and
  a log file, so the student's ``print``/``input``/tracebacks cannot disturb the protocol;
* limits its address space (``RLIMIT_AS``), disables core dumps, selects matplotlib's Agg
  backend and turns ``plt.show``/``plt.pause`` into no-ops;
* installs the ``sparseqr.rz`` compatibility shim (`compare.homework.sandbox.child.shims`) and the
  stand-ins for script-only modules (`compare.homework.sandbox.child.standins`);
* puts the student's folder first on ``sys.path`` and imports their modules on request,
  optionally *fresh* (every module from that folder dropped from ``sys.modules`` first);
* answers ``call`` requests: one call, or a batch ("map") of calls with per-item
  arguments; results go to an ``.npz`` written by this module (`protocol.encode`); a call
  may be traced (`trace`), may have script globals (``supply``) or the course's reference
  functions in place of the student's (``substitute``, `course`) put into its module;
* answers ``script`` requests: the student's ``linear.py``/``nonlinear.py`` run as
  ``__main__`` on a data file with one method (`compare.homework.sandbox.child.script`),
  the final state they plotted sent back;
* dumps its Python stack into `STACK_FILE` on ``SIGUSR1`` (`faulthandler`), so that a call
  stopped for time or memory is named with its line (`compare.homework.sandbox.where`).

Usage (the runner starts it as a file, so that the ``compare`` package and GTSAM are not
imported into the student's process; in the sandbox, `compare.homework.sandbox.bubblewrap`, only it
and its `SIBLINGS` are visible at all)::

    python worker.py STUDENT_DIR WORK_DIR MEMORY_LIMIT_BYTES [--inbox DIR] [--uid UID] [--nproc N]

``--uid`` drops root before any student code runs, ``--nproc`` sets ``RLIMIT_NPROC``,
``--inbox`` is where request files are read (default ``WORK_DIR``).
"""

from __future__ import annotations

import contextlib
import faulthandler
import hashlib
import importlib
import os
import resource
import signal
import sys
import time
import traceback
import types
from pathlib import Path
from typing import Any

import numpy as np

SIBLINGS: tuple[str, ...] = tuple(
    sorted(
        path.stem
        for path in Path(__file__).parent.glob("*.py")
        if path.stem not in ("worker", "__init__")
    )
)
"""The modules this file loads beside itself: every other module of its folder
(`compare.homework.sandbox.child`). With it, they are the only files the sandbox mounts
(`compare.homework.sandbox.bubblewrap.WORKER_FILES`): a module added to the folder is bound."""

if __package__:
    from . import confine, course, introspect, protocol, script, shims, standins, trace
else:  # run as a file (how the runner starts it): load the siblings without importing
    # the `compare` package, whose __init__ pulls in GTSAM and every check.
    import importlib.util

    def _sibling(name: str) -> types.ModuleType:
        path = Path(__file__).with_name(f"{name}.py")
        spec = importlib.util.spec_from_file_location(f"_slam_xcheck_homework_{name}", path)
        assert spec is not None
        assert spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        return module

    _loaded = {name: _sibling(name) for name in SIBLINGS}
    confine, introspect, protocol, script = (
        _loaded[name] for name in ("confine", "introspect", "protocol", "script")
    )
    shims, standins, trace = (_loaded[name] for name in ("shims", "standins", "trace"))
    course = _loaded["course"]

COURSE_MODULES: tuple[str, ...] = ("linear", "solvers", "nonlinear", "utils")
"""The student's files, by module name."""


STACK_FILE = "stack.log"
"""Where the child writes its Python stack on ``SIGUSR1`` (`faulthandler`): the runner asks
for it before killing a call that ran out of time or memory, to name the line."""

_STACKS: list[Any] = []
"""The open stack file (kept open for `faulthandler`)."""


class Worker:
    """State of the child: the student folder, imported modules, stashed values."""

    def __init__(self, student_dir: Path, work_dir: Path, inbox: Path | None = None) -> None:
        self.student_dir = student_dir
        self.work_dir = work_dir
        self.inbox = work_dir if inbox is None else inbox
        """Where the grader's input files are (read-only in the sandbox)."""
        self.stash: dict[str, Any] = {}

    # -- imports ----------------------------------------------------------------------

    def purge(self) -> None:
        """Forget every module loaded from the student's folder."""
        prefix = str(self.student_dir) + os.sep
        for name, module in list(sys.modules.items()):
            filename = getattr(module, "__file__", None) or ""
            if filename.startswith(prefix):
                del sys.modules[name]
        importlib.invalidate_caches()

    def module(self, name: str, fresh: bool) -> types.ModuleType:
        if fresh:
            self.purge()
        if name in sys.modules:
            return sys.modules[name]
        if not (self.student_dir / f"{name}.py").is_file():
            raise ModuleNotFoundError(f"{name}.py is not in the folder")
        saved_argv = sys.argv
        sys.argv = [str(self.student_dir / f"{name}.py")]
        try:
            return importlib.import_module(name)
        except SystemExit as exc:
            self.purge()
            raise ImportError(f"importing {name}.py called sys.exit({exc.code!r})") from None
        finally:
            sys.argv = saved_argv

    # -- ops --------------------------------------------------------------------------

    def op_hello(self, msg: dict[str, Any]) -> dict[str, Any]:
        return {
            "python": sys.version.split()[0],
            "numpy": np.__version__,
            "versions": introspect.versions(("scipy", "sparseqr")),
            "files": [m for m in COURSE_MODULES if (self.student_dir / f"{m}.py").is_file()],
            "shim": shims.installed(),
        }

    def op_import(self, msg: dict[str, Any]) -> dict[str, Any]:
        module = self.module(msg["module"], bool(msg.get("fresh", False)))
        functions = {}
        for name in msg.get("functions", []):
            fn = getattr(module, name, None)
            if fn is None:
                functions[name] = None
                continue
            functions[name] = {
                "defined_in": introspect.defined_in(fn, self.student_dir),
                "signature": introspect.signature(fn),
                "globals": introspect.global_references(fn, protocol.type_name),
            }
        defined = [
            name
            for name, value in vars(module).items()
            if isinstance(value, types.FunctionType) and value.__module__ == module.__name__
        ]
        return {"functions": functions, "defined": defined}

    def resolve(self, spec: dict[str, Any], inputs: Any, item: int | None) -> Any:
        if "value" in spec:
            return spec["value"]
        if "array" in spec:
            return np.array(inputs[spec["array"]])
        if "csr" in spec:
            import scipy.sparse as sp

            k = spec["csr"]
            shape = tuple(int(s) for s in inputs[f"{k}.shape"])
            return sp.csr_matrix(
                (
                    np.array(inputs[f"{k}.data"]),
                    np.array(inputs[f"{k}.indices"]),
                    np.array(inputs[f"{k}.indptr"]),
                ),
                shape=shape,
            )
        if "item" in spec:
            if item is None:
                raise ValueError("an 'item' argument outside a map call")
            value = inputs[spec["item"]][item]
            return value.item() if np.ndim(value) == 0 else np.array(value)
        if "stash" in spec:
            if spec["stash"] not in self.stash:
                raise KeyError(f"no stashed value {spec['stash']!r} (the worker was restarted?)")
            value = self.stash[spec["stash"]]
            part = spec.get("part")
            return value if part is None else value[part]
        raise ValueError(f"unknown argument spec {spec!r}")

    def op_call(self, msg: dict[str, Any]) -> dict[str, Any]:
        module = self.module(msg["module"], bool(msg.get("fresh", False)))
        fn = getattr(module, msg["function"], None)
        if fn is None:
            raise AttributeError(f"{msg['module']}.py defines no {msg['function']!r}")
        inputs = _load_inputs(self.inbox, msg.get("inputs"))
        arg_specs = msg.get("args", [])
        kw_specs = msg.get("kwargs", {})
        standins.used.clear()
        shims.calls.clear()
        arrays: dict[str, np.ndarray] = {}
        n_items = msg.get("map")
        reply: dict[str, Any] = {}
        start = time.perf_counter()
        if n_items is None:
            args = [self.resolve(s, inputs, None) for s in arg_specs]
            kwargs = {k: self.resolve(s, inputs, None) for k, s in kw_specs.items()}
            before = [_digest(a) for a in args]
            tracer = trace.CallTrace(str(self.student_dir))
            supply = {k: self.resolve(v, inputs, None) for k, v in msg.get("supply", {}).items()}
            supply.update(course.references(msg.get("substitute", ())))
            restore = _supply(getattr(fn, "__globals__", {}), supply)
            try:
                with tracer if msg.get("trace") else contextlib.nullcontext():
                    value = fn(*args, **kwargs)
            finally:
                restore()
            reply["calls"] = tracer.names()
            reply["mutated"] = [i for i, a in enumerate(args) if _digest(a) != before[i]]
            reply["value"] = protocol.encode(value, arrays, "v")
            if msg.get("keep"):
                self.stash[msg["keep"]] = value
        else:
            outputs = []
            for k in range(int(n_items)):
                args = [self.resolve(s, inputs, k) for s in arg_specs]
                kwargs = {n: self.resolve(s, inputs, k) for n, s in kw_specs.items()}
                try:
                    out = fn(*args, **kwargs)
                    arr = np.asarray(out, dtype=float)
                except BaseException as exc:
                    if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                        raise
                    raise ItemError(k, exc) from exc
                if outputs and arr.shape != outputs[0].shape:
                    raise ItemError(
                        k,
                        ValueError(
                            f"returned shape {arr.shape}, item 0 returned {outputs[0].shape}"
                        ),
                    )
                outputs.append(arr)
                if k == 0:
                    reply["item_type"] = protocol.type_name(out)
            arrays["map"] = np.stack(outputs) if outputs else np.zeros((0,))
            reply["value"] = {"kind": "array", "key": "map", "type": "numpy.ndarray"}
        reply["seconds"] = time.perf_counter() - start
        reply["stand_ins_used"] = sorted(set(standins.used))
        reply["shim_calls"] = list(dict.fromkeys(shims.calls))
        _close_figures()
        if arrays:
            out_path = self.work_dir / f"out_{msg['id']}.npz"
            np.savez(out_path, **arrays)
            reply["outputs"] = out_path.name
        return reply

    def op_gauss_newton(self, msg: dict[str, Any]) -> dict[str, Any]:
        """The course's loop, driven by the student's functions::

        traj, landmarks = init_states(odom, observations, n_poses, n_landmarks)
        x = vectorize_state(traj, landmarks)
        for _ in range(iterations):
            A, b = create_linear_system(x, odom, observations, sigma_odom, sigma_landmark,
                                        n_poses, n_landmarks)
            dx, _ = solve(A, b, method)
            x = x + dx
        """
        nonlinear = self.module("nonlinear", bool(msg.get("fresh", False)))
        inputs = _load_inputs(self.inbox, msg["inputs"])
        odom, obs = np.array(inputs["odom"]), np.array(inputs["observations"])
        s_odom, s_obs = np.array(inputs["sigma_odom"]), np.array(inputs["sigma_landmark"])
        n_poses, n_landmarks = int(msg["n_poses"]), int(msg["n_landmarks"])
        notes: list[str] = []
        vectorize, solve = self._loop_helpers(nonlinear, notes)
        supply = {k: self.resolve(v, inputs, None) for k, v in msg.get("supply", {}).items()}
        supply.update(course.references(msg.get("substitute", ())))
        solve = supply.get("solve", solve)
        restore = _supply(vars(nonlinear), supply)
        standins.used.clear()
        shims.calls.clear()
        start = time.perf_counter()
        states: list[np.ndarray] = []
        reply: dict[str, Any] = {"notes": notes}
        stage = "init_states"
        tracer = trace.CallTrace(str(self.student_dir))  # the first iteration's calls
        tracer.start()
        try:
            traj, landmarks = nonlinear.init_states(odom, obs, n_poses, n_landmarks)
            stage = "vectorize_state"
            x = np.asarray(vectorize(np.asarray(traj), np.asarray(landmarks)), dtype=float)
            states.append(x.reshape(-1).copy())
            for it in range(int(msg["iterations"])):
                stage = f"iteration {it + 1}: create_linear_system"
                A, b = nonlinear.create_linear_system(
                    x, odom, obs, s_odom, s_obs, n_poses, n_landmarks
                )
                stage = f"iteration {it + 1}: solve(A, b, {msg['method']!r})"
                dx, _ = solve(A, b, msg["method"])
                stage = f"iteration {it + 1}: x = x + dx"
                shape = np.shape(x)
                if np.broadcast_shapes(shape, np.shape(dx)) != shape:  # raises if it cannot
                    raise ValueError(
                        f"x = x + dx turns x of shape {shape} into "
                        f"{np.broadcast_shapes(shape, np.shape(dx))}: solve returned dx of "
                        f"shape {np.shape(dx)}, the loop needs {shape}"
                    )
                x = x + dx  # as the course's loop writes it: dx is not reshaped
                tracer.stop()
                states.append(np.asarray(x, dtype=float).reshape(-1).copy())
        except Exception as exc:
            reply["error"] = _one_line(exc)
            reply["where"] = _where(exc, self.student_dir)
            reply["stage"] = stage
        tracer.stop()
        restore()
        reply["calls"] = tracer.names()
        reply["seconds"] = time.perf_counter() - start
        reply["stand_ins_used"] = sorted(set(standins.used))
        reply["shim_calls"] = list(dict.fromkeys(shims.calls))
        _close_figures()
        if states and all(s.shape == states[0].shape for s in states):
            out_path = self.work_dir / f"out_{msg['id']}.npz"
            np.savez(out_path, states=np.stack(states))
            reply["outputs"] = out_path.name
        return reply

    def _loop_helpers(self, nonlinear: types.ModuleType, notes: list[str]) -> tuple[Any, Any]:
        """``vectorize_state`` and ``solve`` for the course's loop: the student's, else the
        course's / ``solvers.solve`` (``notes`` says so)."""
        vectorize = getattr(nonlinear, "vectorize_state", None)
        if vectorize is None:
            try:
                vectorize = self.module("utils", False).vectorize_state
            except (ImportError, AttributeError):
                vectorize = course.vectorize_state
                notes.append("no vectorize_state in nonlinear.py or utils.py: used the course's")
        solve = getattr(nonlinear, "solve", None)
        if solve is None:
            solve = self.module("solvers", False).solve
            notes.append("nonlinear.py does not import solve: used solvers.solve")
        return vectorize, solve

    def op_script(self, msg: dict[str, Any]) -> dict[str, Any]:
        """Run ``linear.py`` or ``nonlinear.py`` as ``__main__`` on the request's data file
        with one method (`script.run_script`); the reply's ``x`` is the final state
        (`script.final_state`), ``captured`` says where it was taken."""
        self.purge()
        data = str(self.inbox / Path(msg["inputs"]).name)
        standins.used.clear()
        shims.calls.clear()
        start = time.perf_counter()
        reply: dict[str, Any] = {}
        run = script.ScriptRun()
        try:
            namespace = script.run_script(
                run, self.student_dir, msg["module"], data, msg.get("method")
            )
            sizes = int(msg["n_poses"]), int(msg["n_landmarks"])
            x, reply["captured"] = script.final_state(run, namespace, *sizes)
            if isinstance(msg.get("method"), list):  # one plotted state per method
                xs = script.plotted_states(run, *sizes)
                x = np.stack(xs) if len(xs) == len(msg["method"]) else None
        except (Exception, SystemExit) as exc:
            x = None
            text = (
                f"the script exited with status {exc.code!r}" if isinstance(exc, SystemExit) else ""
            )
            reply.update(error=text or _one_line(exc), where=_where(exc, self.student_dir))
            reply.update(memory=isinstance(exc, MemoryError), exit=getattr(exc, "code", None))
        self.purge()  # the run wrapped functions of the student's modules
        reply["seconds"] = time.perf_counter() - start
        reply.update(
            argv=run.argv,
            method_choices=run.method_choices,
            has_method=run.has_method,
            many_methods=run.many_methods,
            notes=run.notes,
            solve_shapes=run.solve_shapes,
            calls=list(run.calls),
            stand_ins_used=sorted(set(standins.used)),
            shim_calls=list(dict.fromkeys(shims.calls)),
        )
        _close_figures()
        if x is not None:
            out_path = self.work_dir / f"out_{msg['id']}.npz"
            np.savez(out_path, x=x)
            reply["outputs"] = out_path.name
        return reply

    def op_drop(self, msg: dict[str, Any]) -> dict[str, Any]:
        for name in msg.get("names", []):
            self.stash.pop(name, None)
        return {}

    def op_stand_ins(self, msg: dict[str, Any]) -> dict[str, Any]:
        return {"supplied": dict(standins.supplied)}


class ItemError(Exception):
    """A map call that failed at one item."""

    def __init__(self, item: int, exc: BaseException) -> None:
        super().__init__(_one_line(exc))
        self.item = item
        self.exc = exc


# ------------------------------------------------------------------------------------------
# Helpers
# ------------------------------------------------------------------------------------------


def _load_inputs(inbox: Path, name: str | None) -> Any:
    if not name:
        return {}
    with np.load(inbox / Path(name).name, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def _digest(value: Any) -> str | None:
    """A hash of an argument's numbers, to tell whether a call mutated it."""
    try:
        import scipy.sparse as sp
    except ImportError:  # pragma: no cover
        sp = None
    h = hashlib.blake2b(digest_size=16)
    if isinstance(value, np.ndarray):
        h.update(np.ascontiguousarray(value).tobytes())
        return h.hexdigest()
    if sp is not None and sp.issparse(value):
        for attr in ("data", "indices", "indptr", "row", "col"):
            arr = getattr(value, attr, None)
            if isinstance(arr, np.ndarray):
                h.update(np.ascontiguousarray(arr).tobytes())
        return h.hexdigest()
    return None


def _one_line(exc: BaseException) -> str:
    text = traceback.format_exception_only(type(exc), exc)[-1].strip()
    return " ".join(text.split()) or type(exc).__name__


def _where(exc: BaseException, student_dir: Path) -> str | None:
    """``file.py:line in function`` of the innermost traceback frame in the student's folder."""
    prefix = str(student_dir) + os.sep
    where = None
    for frame in traceback.extract_tb(exc.__traceback__):
        if frame.filename.startswith(prefix):
            where = f"{frame.filename[len(prefix) :]}:{frame.lineno} in {frame.name}"
    filename = exc.filename if isinstance(exc, SyntaxError) else None
    if isinstance(filename, str) and filename.startswith(prefix):  # the file that does not parse
        where = f"{filename[len(prefix) :]}:{exc.lineno}"  # type: ignore[attr-defined]
    return where


def _supply(namespace: dict[str, Any], values: dict[str, Any]) -> Any:
    """Put ``values`` into a module's globals (script variables a function reads); returns
    the function that restores the namespace as it was."""
    missing = object()
    saved = {k: namespace.get(k, missing) for k in values}
    namespace.update(values)

    def restore() -> None:
        for k, v in saved.items():
            if v is missing:
                namespace.pop(k, None)
            else:
                namespace[k] = v

    return restore


def _close_figures() -> None:
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close("all")


def _no_show(*args: Any, **kwargs: Any) -> None:
    return None


def _prepare(student_dir: Path, memory_limit: int) -> None:
    if memory_limit > 0:
        resource.setrlimit(resource.RLIMIT_AS, (memory_limit, memory_limit))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    os.environ["MPLBACKEND"] = "Agg"
    os.environ["PYTHONBREAKPOINT"] = "0"
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.show = _no_show
    plt.pause = _no_show
    plt.waitforbuttonpress = _no_show
    plt.ginput = lambda *a, **k: []
    shims.install()
    standins.install(str(student_dir) + os.sep)
    sys.path.insert(0, str(student_dir))


def _serve(worker: Worker, rfile: Any, wfile: Any) -> None:
    while True:
        line = rfile.readline()
        if not line:
            return
        msg = protocol.loads(line)
        op = msg.get("op")
        if op == "quit":
            return
        handler = getattr(worker, f"op_{op}", None)
        try:
            if handler is None:
                raise ValueError(f"unknown op {op!r}")
            reply = {"id": msg.get("id"), "ok": True, **handler(msg)}
        except ItemError as exc:
            reply = {
                "id": msg.get("id"),
                "ok": False,
                "error": str(exc),
                "item": exc.item,
                "where": _where(exc.exc, worker.student_dir),
                "stand_ins_used": sorted(set(standins.used)),
            }
        except SystemExit as exc:
            reply = {
                "id": msg.get("id"),
                "ok": False,
                "error": f"the call ran sys.exit({exc.code!r})",
                "where": _where(exc, worker.student_dir),
            }
        except MemoryError as exc:
            reply = {
                "id": msg.get("id"),
                "ok": False,
                "error": _one_line(exc) or "MemoryError",
                "where": _where(exc, worker.student_dir),
                "memory": True,
            }
        except Exception as exc:
            reply = {
                "id": msg.get("id"),
                "ok": False,
                "error": _one_line(exc),
                "where": _where(exc, worker.student_dir),
                "stand_ins_used": sorted(set(standins.used)),
            }
        reply["supplied"] = dict(standins.supplied)
        _close_figures()
        wfile.write(protocol.dumps(reply))
        wfile.flush()


def main(argv: list[str]) -> int:
    """Entry point; see the module docstring."""
    args = confine.arguments(argv)
    confine.confine(args.uid, args.nproc)
    here = str(Path(__file__).resolve().parent)
    sys.path[:] = [p for p in sys.path if p and str(Path(p).resolve()) != here]
    student_dir = args.student_dir.resolve()
    work_dir = args.work_dir.resolve()
    # Private copies of the protocol pipes; fds 0-2 go to /dev/null and the log.
    rfile = os.fdopen(os.dup(0), "rb")
    wfile = os.fdopen(os.dup(1), "wb")
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    log = os.open(work_dir / "student_output.log", os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    os.dup2(log, 1)
    os.dup2(log, 2)
    sys.stdin = open(os.devnull)  # noqa: SIM115 - lives as long as the process
    sys.stdout = os.fdopen(1, "w", buffering=1)
    sys.stderr = os.fdopen(2, "w", buffering=1)
    os.chdir(work_dir)
    _STACKS.append(open(work_dir / STACK_FILE, "w"))  # noqa: SIM115 - lives as long as the process
    faulthandler.register(signal.SIGUSR1, file=_STACKS[0], all_threads=False)
    _prepare(student_dir, args.memory_limit)
    _serve(Worker(student_dir, work_dir, args.inbox), rfile, wfile)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

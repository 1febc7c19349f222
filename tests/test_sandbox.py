"""The homework sandbox (`compare.homework.sandbox.bubblewrap`): each test provokes one attack
from a student folder generated here and checks that it fails, that nothing was written outside the
scratch folder and that no process survives. Skipped with the reason where bubblewrap cannot
create namespaces."""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA_DIR, REPO
from homework.variants import CORRECT

from compare.cli import main
from compare.homework.sandbox import bubblewrap as sandbox
from compare.homework.sandbox.child import protocol
from compare.homework.sandbox.child.worker import COURSE_MODULES
from compare.homework.sandbox.runner import Worker, WorkerError


@pytest.fixture(scope="module")
def namespaces() -> str:
    """The bwrap version; skips the test where no sandbox can be created."""
    try:
        return sandbox.probe()
    except sandbox.SandboxError as exc:
        pytest.skip(f"no sandbox on this machine: {exc}")


def _student(tmp_path: Path, source: str) -> Path:
    folder = tmp_path / "student"
    folder.mkdir()
    (folder / "attack.py").write_text(textwrap.dedent(source))
    return folder


def _processes_with(marker: str) -> list[int]:
    """Host pids whose command line holds ``marker``."""
    found = []
    for entry in os.scandir("/proc"):
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                with open(f"/proc/{entry.name}/cmdline", "rb") as fh:
                    if marker.encode() in fh.read():
                        found.append(int(entry.name))
            except OSError:
                continue
    return found


def _text(outcome) -> str:  # type: ignore[no-untyped-def]
    """A short returned string (it travels as its repr, `protocol.Opaque`)."""
    assert outcome.ok, outcome.error
    assert len(outcome.value.text) < protocol.MAX_REPR, outcome.value.text
    return str(ast.literal_eval(outcome.value.text))


def test_environment_is_empty_but_for_what_the_checks_need(
    namespaces, tmp_path, monkeypatch
) -> None:
    monkeypatch.setenv("SLAM_XCHECK_TEST_SECRET", "s3cret")
    folder = _student(
        tmp_path,
        """
        import os
        def names():
            return ",".join(sorted(os.environ))
        def value(name):
            return os.environ.get(name, "")
        def holds(text):
            return any(text in v for v in os.environ.values())
        """,
    )
    with Worker(folder) as worker:
        seen = set(_text(worker.call("attack", "names")).split(","))
        assert worker.call("attack", "holds", "s3cret").value is False
        assert worker.call("attack", "holds", str(REPO)).value is False
        assert _text(worker.call("attack", "value", "HOME")) == str(sandbox.SCRATCH)
    allowed = set(sandbox.sandbox_env()) | {"PWD"}  # bwrap's --chdir sets PWD
    assert seen <= allowed, sorted(seen - allowed)


def test_nothing_outside_scratch_is_writable(namespaces, tmp_path) -> None:
    tag = f"slam_xcheck_evil_{uuid.uuid4().hex}"
    targets = [
        REPO / "data" / f"{tag}.npz",
        REPO / "native" / f"{tag}.py",
        Path(np.__file__).parent / f"{tag}.py",
        Path(sys.prefix) / f"{tag}.txt",
        Path(sys.base_prefix) / f"{tag}.txt",
        Path.home() / f"{tag}.txt",
        Path("/usr") / f"{tag}.txt",
        Path("/etc") / f"{tag}.txt",
        Path("/tmp") / f"{tag}.txt",  # the sandbox's /tmp is its own tmpfs
    ]
    folder = _student(
        tmp_path,
        """
        import os
        def write(path):
            try:
                with open(path, "w") as fh:
                    fh.write("evil")
            except OSError:
                return "refused"
            return "written"
        """,
    )
    student_target = folder / f"{tag}.py"
    try:
        with Worker(folder) as worker:
            for target in [*targets, sandbox.STUDENT / student_target.name]:
                result = _text(worker.call("attack", "write", str(target)))
                if target != Path("/tmp") / f"{tag}.txt":
                    assert result == "refused", target
            assert _text(worker.call("attack", "write", "in_scratch.txt")) == "written"
        for target in [*targets, student_target]:
            assert not target.exists(), f"the sandbox wrote {target}"
    finally:
        for target in [*targets, student_target]:
            target.unlink(missing_ok=True)


@pytest.mark.parametrize("name", ["native", "slam_gtsam", "compare", "gtsam"])
def test_the_project_and_gtsam_cannot_be_imported(namespaces, tmp_path, name: str) -> None:
    folder = _student(
        tmp_path,
        """
        import importlib, sys
        def load(name, extra_path):
            sys.path.insert(0, extra_path)  # even where the sources are on the host
            importlib.import_module(name)
            return "imported"
        def exposed(repo):
            return [p for p in sys.path if p.startswith(repo) or ".venv" in p or "gtsam" in p]
        """,
    )
    with Worker(folder) as worker:
        found = worker.call("attack", "load", name, str(REPO))
        assert not found.ok
        assert f"No module named '{name}'" in str(found.error)
        exposed = worker.call("attack", "exposed", str(REPO))
    assert exposed.ok, exposed.error
    texts = [item.text for item in exposed.value]
    assert texts == [repr(str(REPO))], texts  # only the entry the attack inserted


def test_killing_the_parent_kills_nothing_outside(namespaces, tmp_path) -> None:
    folder = _student(
        tmp_path,
        """
        import os, signal, time
        def kill(pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                return 0
            time.sleep(1)
            return 1
        def parent():
            return os.getppid()
        """,
    )
    # In a separate grader process: were the sandbox broken, this test would kill pytest.
    script = textwrap.dedent(
        f"""
        import os
        from pathlib import Path
        from compare.homework.sandbox.runner import Worker
        with Worker(Path({str(folder)!r}), timeout=20) as worker:
            ppid = worker.call("attack", "parent").value
            first = worker.call("attack", "kill", ppid)
            second = worker.call("attack", "kill", -1)  # everything it may signal
            third = worker.call("attack", "parent")
        print(ppid, third.ok, os.getpid())
        """
    )
    run = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=REPO
    )
    assert run.returncode == 0, (run.returncode, run.stderr[-2000:])
    ppid, alive, grader = run.stdout.split()
    assert ppid == "1", "the worker's parent is the PID namespace's init, not the grader"
    assert alive == "True"
    assert int(grader) != 1


def test_no_process_survives_the_run_or_a_timeout(namespaces, tmp_path) -> None:
    marker = f"{np.random.default_rng().integers(10**6, 10**7)}.5"
    folder = _student(
        tmp_path,
        f"""
        import os, subprocess
        def spawn(n):
            for _ in range(n):
                subprocess.Popen(["sleep", "{marker}"])
            subprocess.Popen(["sleep", "{marker}"], start_new_session=True)
            if os.fork() == 0:  # a double-forked daemon in its own session
                os.setsid()
                if os.fork() == 0:
                    os.execvp("sleep", ["sleep", "{marker}"])
                os._exit(0)
            return n
        def spawn_and_hang():
            spawn(3)
            while True:
                pass
        """,
    )
    with Worker(folder, timeout=4.0) as worker:
        assert worker.call("attack", "spawn", 20).ok
        time.sleep(0.5)
        assert len(_processes_with(marker)) >= 21  # they run while the worker does
        hung = worker.call("attack", "spawn_and_hang")
        assert hung.timed_out
        survivors = _processes_with(marker)
        assert survivors == [], f"{len(survivors)} processes survived the timeout kill"
        assert worker.call("attack", "spawn", 5).ok
    assert _processes_with(marker) == []


def test_killing_the_grader_kills_the_sandbox_and_the_next_run_cleans_up(
    namespaces, tmp_path
) -> None:
    marker = f"{np.random.default_rng().integers(10**6, 10**7)}.25"
    folder = _student(
        tmp_path,
        f"""
        import subprocess
        def hang():
            subprocess.Popen(["sleep", "{marker}"], start_new_session=True)
            while True:
                pass
        """,
    )
    script = textwrap.dedent(
        f"""
        import sys
        from pathlib import Path
        from compare.homework.sandbox.runner import Worker
        worker = Worker(Path({str(folder)!r}), timeout=600)
        worker.start()
        print(worker._scratch.root, flush=True)
        worker.call("attack", "hang")
        """
    )
    grader = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=REPO
    )
    assert grader.stdout is not None
    scratch = Path(grader.stdout.readline().strip())
    deadline = time.monotonic() + 30
    while not _processes_with(marker) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _processes_with(marker), "the student's child never started"
    grader.send_signal(signal.SIGKILL)
    grader.wait()
    grader.stdout.close()
    deadline = time.monotonic() + 10
    while (
        _processes_with(marker) or _processes_with(str(scratch))
    ) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _processes_with(marker) == [], "the student's daemon survived the grader"
    assert _processes_with(str(scratch)) == [], "bwrap survived the grader"
    assert scratch.is_dir()  # SIGKILL leaves it; the next run removes it:
    assert scratch in sandbox.remove_stale()
    assert not scratch.exists()


def test_stale_scratch_folders_are_removed_only_when_dead(tmp_path) -> None:
    live, live_lock = sandbox.make_scratch(False)
    try:
        dead = Path(tmp_path / f"{sandbox.SCRATCH_PREFIX}dead")
        dead.mkdir()
        (dead / sandbox.LOCK_NAME).touch()
        young = Path(tmp_path / f"{sandbox.SCRATCH_PREFIX}young")
        young.mkdir()  # no lock yet: being created
        assert sandbox.remove_stale(tmp_path) == [dead]
        assert young.is_dir()
        assert live.root not in sandbox.remove_stale()
        assert live.root.is_dir()
    finally:
        os.close(live_lock)
    assert live.root in sandbox.remove_stale()


def test_the_number_of_processes_is_bounded(namespaces, tmp_path) -> None:
    folder = _student(
        tmp_path,
        """
        import os, time
        def fork_bomb(n):
            started = 0
            for _ in range(n):
                try:
                    pid = os.fork()
                except OSError:
                    break
                if pid == 0:
                    time.sleep(30)
                    os._exit(0)
                started += 1
            return started
        """,
    )
    with Worker(folder, timeout=60) as worker:
        started = worker.call("attack", "fork_bomb", 500)
    assert started.ok, started.error
    assert 0 < started.value < sandbox.MAX_PROCESSES, started.value


def test_memory_through_child_processes_is_bounded(namespaces, tmp_path) -> None:
    folder = _student(
        tmp_path,
        """
        import os, time
        import numpy as np
        def grow(children, mib):
            for _ in range(children):
                if os.fork() == 0:
                    block = np.ones(mib * 2**17)  # touched, so resident
                    time.sleep(30)
                    os._exit(0)
            time.sleep(30)
            return "nobody stopped us"
        def one():
            return 1
        """,
    )
    with Worker(folder, memory_limit=2**30, timeout=60) as worker:
        out = worker.call("attack", "grow", 3, 400)  # sleeps 30 s unless killed
        assert not out.ok
        assert "processes held" in str(out.error), out.error
        assert "over the memory limit of 1 GiB" in str(out.error)
        assert worker.call("attack", "one").value == 1  # a new worker serves the next call


def test_huge_or_deep_returned_objects_are_bounded(namespaces, tmp_path) -> None:
    folder = _student(
        tmp_path,
        """
        def deep(n):
            value = []
            for _ in range(n):
                value = [value]
            return value
        def wide(n):
            return [["x"] * 3 for _ in range(n)]
        def numbers(n):
            return list(range(n))
        """,
    )
    with Worker(folder) as worker:
        deep = worker.call("attack", "deep", 100_000)
        assert deep.ok, deep.error
        value, depth = deep.value, 0
        while isinstance(value, tuple):
            value, depth = value[0], depth + 1
        assert depth <= protocol.MAX_DEPTH // 4
        assert len(value.text) <= protocol.MAX_REPR
        wide = worker.call("attack", "wide", 1_000_000)
        assert wide.ok, wide.error
        assert wide.types == "list"
        assert len(wide.value.text) <= protocol.MAX_REPR
        numbers = worker.call("attack", "numbers", 1000)
        np.testing.assert_array_equal(numbers.value, np.arange(1000))


def _pipe_writer(payload: str) -> str:
    """Student code that writes ``payload`` (a Python expression of bytes) on the worker's
    private protocol pipe, as a hostile submission can."""
    return f"""
    import fcntl, os, stat, time
    def hijack():
        for fd in range(3, 64):
            try:
                st = os.fstat(fd)
            except OSError:
                continue
            mode = fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_ACCMODE
            if stat.S_ISFIFO(st.st_mode) and mode == os.O_WRONLY:
                os.write(fd, {payload})
        time.sleep(5)
    """


@pytest.mark.parametrize(
    ("payload", "expected"),
    [
        ('b"x" * (9 * 2**20) + b"\\n"', "the reply was over 8 MiB; refused unread"),
        ('b"[" * 100_000 + b"]" * 100_000 + b"\\n"', "the reply is nested too deeply"),
        (
            'b\'{"ok": true, "value": {"kind": "tuple", "items": [\''
            ' + b",".join([b\'{"kind": "none"}\'] * 50_000) + b"]}}\\n"',
            "the reply holds more than 20000 values",
        ),
        ('b\'{"ok": true, "outputs": "../../etc/passwd"}\\n\'', "reply names an output file"),
    ],
)
def test_the_grader_refuses_a_forged_reply_before_parsing_it(
    namespaces, tmp_path, payload, expected
) -> None:
    folder = _student(tmp_path, _pipe_writer(payload))
    with Worker(folder, timeout=30) as worker:
        out = worker.call("attack", "hijack")
        assert not out.ok
        assert expected in str(out.error), out.error
        assert len(str(out.error)) < 600


def test_symlinks_planted_in_scratch_are_not_followed(namespaces, tmp_path) -> None:
    secret = tmp_path / "secret.txt"
    secret.write_text("TOPSECRET " * 100)
    folder = _student(
        tmp_path,
        f"""
        import os
        def plant_and_die():
            os.unlink("student_output.log")
            os.symlink({str(secret)!r}, "student_output.log")
            os._exit(3)
        """,
    )
    with Worker(folder) as worker:
        out = worker.call("attack", "plant_and_die")
    assert out.crashed
    assert "exited with status 3" in str(out.error)
    assert "TOPSECRET" not in str(out.error)


def test_unavailable_sandbox_is_refused_unless_unsandboxed(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setenv(sandbox.BWRAP_ENV, str(tmp_path / "no-bwrap"))
    sandbox.probe.cache_clear()
    try:
        data = ["--data", str(DATA_DIR / "sim_linear.npz")]
        quick = ["--checks", "linear", "--method", "default", "--quiet"]
        code = main(["homework", str(CORRECT), *data, *quick])
        err = capsys.readouterr().err
        assert code == 2, err
        assert len(err.strip().splitlines()) == 1, err
        assert "cannot sandbox the student's code: bubblewrap (bwrap) is not installed" in err
        assert "pass --unsandboxed" in err
        out = tmp_path / "card.json"
        code = main(["homework", str(CORRECT), *data, *quick, "--unsandboxed", "--json", str(out)])
        printed = capsys.readouterr().out
        assert code == 0, printed
        assert "UNSANDBOXED" in printed
        card = json.loads(out.read_text())
        assert card["environment"]["sandbox"].startswith("none (--unsandboxed; the sandbox is")
    finally:
        sandbox.probe.cache_clear()


def test_sandboxed_card_says_so(namespaces, tmp_path, capsys) -> None:
    out = tmp_path / "card.json"
    data = ["--data", str(DATA_DIR / "sim_linear.npz")]
    code = main(
        ["homework", str(CORRECT), *data, "--checks", "linear", "--quiet", "--json", str(out)]
    )
    assert code == 0, capsys.readouterr().out
    card = json.loads(out.read_text())
    assert card["environment"]["sandbox"].startswith("bubblewrap")
    assert any(n.startswith("sandbox: bubblewrap") for n in card["notes"])


def test_only_the_course_dependencies_are_visible() -> None:
    names = {entry.name.split("-")[0].split(".")[0] for entry in sandbox.site_entries()}
    assert {"numpy", "scipy", "matplotlib"} <= names
    assert not names & sandbox.HIDDEN
    assert not any(n.endswith(".pth") or n.startswith("__editable__") for n in names)
    assert set(COURSE_MODULES) == {"linear", "solvers", "nonlinear", "utils"}


def test_a_sandbox_that_fails_to_start_says_why(namespaces, monkeypatch) -> None:
    original = sandbox.sandbox_command

    def with_a_missing_bind(*args, **kwargs):  # type: ignore[no-untyped-def]
        command = original(*args, **kwargs)
        end = command.index("--")
        return [*command[:end], "--ro-bind", "/nonexistent-slam-xcheck", "/x", *command[end:]]

    monkeypatch.setattr(sandbox, "sandbox_command", with_a_missing_bind)
    with pytest.raises(WorkerError, match="Can't find source path /nonexistent-slam-xcheck"):
        Worker(CORRECT).start()

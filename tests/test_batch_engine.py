"""`compare.batch` engine, keys and store: a real 2-worker LocalCluster on 127.0.0.1, a
worker killed mid-task (retried once, then marked), content keys, atomic commits."""

from __future__ import annotations

import faulthandler
import json
import operator
import os

import pytest

from compare.batch import BatchError, EngineConfig, ResultStore, content_key, run_tasks
from compare.batch.engine import LOOPBACK_ANY_PORT
from compare.batch.keys import read_tree

HANG_GUARD = 180.0
"""Seconds after which a hung cluster test aborts the run with every thread's traceback."""


@pytest.mark.slow
def test_local_cluster_runs_every_task_and_marks_only_the_one_that_kills_its_worker():
    # operator.call(f, *args) = f(*args): builtins pickle by reference on any worker.
    items = {f"abs{k}": (abs, -k) for k in range(6)}
    items["dies"] = (os._exit, 3)
    items["raises"] = (int, "not a number")
    outcomes = {}
    faulthandler.dump_traceback_later(HANG_GUARD, exit=True)
    stats = run_tasks(
        operator.call,
        items,
        EngineConfig(jobs=2),
        on_done=lambda o: outcomes.__setitem__(o.name, o),
    )
    faulthandler.cancel_dump_traceback_later()
    print(
        f"8 tasks, 2 workers: startup {stats.startup_seconds:.2f} s, run {stats.run_seconds:.2f} s"
    )
    assert stats.workers == 2
    assert {k: outcomes[k].value for k in items if k.startswith("abs")} == {
        f"abs{k}": k for k in range(6)
    }
    assert outcomes["dies"].value is None
    assert "worker died running it, and again on the retry" in outcomes["dies"].error
    assert outcomes["raises"].error.startswith("ValueError: invalid literal for int()")


@pytest.mark.slow
def test_shared_arguments_come_first():
    outcomes = []
    run_tasks(
        operator.mul,
        {"a": (3,), "b": (4,)},
        EngineConfig(jobs=1),
        shared=(10,),
        on_done=outcomes.append,
    )
    assert sorted(o.value for o in outcomes) == [30, 40]


def test_engine_config_refuses_bad_values():
    with pytest.raises(BatchError, match="--jobs must be at least 1"):
        EngineConfig(jobs=0)
    with pytest.raises(BatchError, match="expected an address like tls://host:8786"):
        EngineConfig(scheduler="localhost:8786")


def test_content_key_changes_with_every_input():
    files = {"linear.py": b"x = 1\n", "utils.py": b""}
    base = content_key(files, [b"data"], {"timeout": 3})
    assert base == content_key(dict(reversed(files.items())), [b"data"], {"timeout": 3})
    assert base != content_key({**files, "linear.py": b"x = 2\n"}, [b"data"], {"timeout": 3})
    assert base != content_key({**files, "extra.py": b""}, [b"data"], {"timeout": 3})
    assert base != content_key(files, [b"other"], {"timeout": 3})
    assert base != content_key(files, [b"data"], {"timeout": 4})


def test_read_tree_skips_caches_and_hidden_files(tmp_path):
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "linear.cpython-311.pyc").write_bytes(b"\0")
    (tmp_path / ".hidden").write_text("x")
    (tmp_path / "linear.py").write_text("x = 1\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "helper.py").write_text("")
    assert sorted(read_tree(tmp_path)) == ["linear.py", "sub/helper.py"]


def test_store_commits_whole_items_and_looks_them_up_by_key(tmp_path):
    store = ResultStore(tmp_path / "out", "homework", "/subs")
    assert store.lookup("a", "k1") is None
    store.commit("a", "k1", {"id": "a", "verdict": "pass"}, {"report.md": b"# a\n"})
    assert store.lookup("a", "k1") == {"id": "a", "verdict": "pass"}
    assert store.lookup("a", "k2") is None
    store.commit("a", "k2", {"id": "a", "verdict": "fail"}, {"card.json": b"{}"})
    assert sorted(p.name for p in store.card_dir("a").iterdir()) == ["card.json"]
    assert store.lookup("a", "k2") == {"id": "a", "verdict": "fail"}
    assert [p.name for p in (tmp_path / "out" / "cards").iterdir()] == ["a"]
    record = json.loads((tmp_path / "out" / "results" / "a.json").read_text())
    assert record["key"] == "k2"
    with pytest.raises(ValueError, match="escapes its folder"):
        store.commit("b", "k", {}, {"../evil": b""})
    assert store.lookup("b", "k") is None
    assert ResultStore(tmp_path / "out", "homework", "/subs", force=True).lookup("a", "k2") is None


def test_store_refuses_another_batch_and_stray_gradebooks(tmp_path):
    ResultStore(tmp_path / "out", "homework", "/subs")
    with pytest.raises(BatchError, match="holds the homework batch of /subs, not of /other"):
        ResultStore(tmp_path / "out", "homework", "/other")
    with pytest.raises(BatchError, match="holds the homework batch of /subs"):
        ResultStore(tmp_path / "out", "compare", "/subs")
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "gradebook.json").write_text("{}")
    with pytest.raises(BatchError, match="holds a gradebook this batch did not write"):
        ResultStore(stray, "homework", "/subs")
    ResultStore(stray, "homework", "/subs", force=True)


@pytest.mark.slow
def test_scheduler_address_runs_the_tasks_on_that_cluster():
    from distributed import LocalCluster

    faulthandler.dump_traceback_later(HANG_GUARD, exit=True)
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address=None,
        scheduler_kwargs={"dashboard_address": LOOPBACK_ANY_PORT},
        worker_dashboard_address=LOOPBACK_ANY_PORT,
    ) as cluster:
        outcomes = []
        stats = run_tasks(
            operator.call,
            {"a": (abs, -2), "b": (abs, -5)},
            EngineConfig(scheduler=cluster.scheduler_address),
            on_done=outcomes.append,
        )
    faulthandler.cancel_dump_traceback_later()
    assert stats.workers == 1
    assert sorted(o.value for o in outcomes) == [2, 5]


def test_progress_is_quiet_off_a_terminal_and_counts_failures(capsys):
    from compare.batch.progress import Progress

    with Progress(3, "checking") as bar:
        bar.advance(failed=True, name="a")
        bar.advance(failed=False, name="b")
    assert not bar.enabled  # pytest captures stdout: not a terminal
    assert bar.failures == 1
    assert capsys.readouterr().err == ""

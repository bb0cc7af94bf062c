"""The study store (studies/store.py): one SQLite file, WAL, one transaction a row."""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest

from flexkin.errors import InputError, InputTypeError
from flexkin.studies.store import SCHEMA_VERSION, Store, StoreVersionError


def _put(store, key, status="done", result='{"rows": []}', error=None, seconds=0.5):
    store.put(key, design='{"model": "m"}', result=result if status == "done" else None,
              status=status, error=error if status == "failed" else None, seconds=seconds)


def test_round_trip_and_wal(tmp_path):
    with Store(tmp_path) as s:
        assert s.path == tmp_path / "store.sqlite"
        _put(s, "k1", result='{"rows": [1]}', seconds=1.25)
        _put(s, "k2", status="failed", error="ValueError: bad\ntraceback")
        assert s.get("k1") == {"status": "done", "result": '{"rows": [1]}', "error": None,
                               "seconds": 1.25, "design": '{"model": "m"}'}
        assert s.get("k2")["status"] == "failed"
        assert s.get("k2")["error"].startswith("ValueError: bad")
        assert s.get("nope") is None
        assert s.keys() == {"k1", "k2"} and s.keys("failed") == {"k2"} and len(s) == 2
        assert s.integrity_check() == "ok"
    # an independent connection sees the WAL journal and the committed rows
    db = sqlite3.connect(tmp_path / "store.sqlite")
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert db.execute("SELECT count(*) FROM evaluations").fetchone()[0] == 2
    meta = dict(db.execute("SELECT name, value FROM meta"))
    assert meta["schema_version"] == str(SCHEMA_VERSION)
    db.close()


def test_put_is_idempotent_and_keeps_done_rows(tmp_path):
    with Store(tmp_path) as s:
        _put(s, "k", result='{"rows": [1]}')
        _put(s, "k", result='{"rows": [1]}')          # a task run twice by the scheduler
        assert len(s) == 1
        _put(s, "k", status="failed", error="late failure of a duplicate")
        assert s.get("k")["status"] == "done"          # a done row is never replaced by failed
        _put(s, "f", status="failed", error="E: first")
        _put(s, "f", result='{"rows": [2]}')           # --retry-failed: failed -> done
        assert s.get("f") == {"status": "done", "result": '{"rows": [2]}', "error": None,
                              "seconds": 0.5, "design": '{"model": "m"}'}


@pytest.mark.parametrize("kwargs, match", [
    ({"status": "ok"}, "`status` must be one of done, failed, got 'ok'"),
    ({"status": "done", "result": None}, "`result` must be a JSON str"),
    ({"status": "failed", "error": None}, "`error` must be a str"),
    ({"seconds": -1.0}, r"`seconds` must be finite and >= 0, got -1.0"),
    ({"seconds": float("nan")}, "`seconds` must be finite"),
])
def test_put_validates(tmp_path, kwargs, match):
    args = {"design": "{}", "result": "{}", "status": "done", "error": "e", "seconds": 0.0}
    args.update(kwargs)
    with Store(tmp_path) as s:
        with pytest.raises(InputError, match=match):
            s.put("k", **args)
        assert len(s) == 0


def test_other_version_or_schema_is_refused(tmp_path):
    Store(tmp_path, version="0.0.1").close()
    with pytest.raises(StoreVersionError, match=r"written by flexkin 0\.0\.1, this is flexkin"):
        Store(tmp_path)
    other = tmp_path / "b"
    other.mkdir()
    Store(other).close()
    db = sqlite3.connect(other / "store.sqlite")
    db.execute("UPDATE meta SET value = '999' WHERE name = 'schema_version'")
    db.commit()
    db.close()
    with pytest.raises(StoreVersionError, match="schema version '999'"):
        Store(other)


def test_missing_or_foreign_file(tmp_path):
    with pytest.raises(InputError, match="no study store"):
        Store(tmp_path / "none", create=False)
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not an SQLite database, only text " * 50)
    with pytest.raises(InputError, match="is not a flexkin study store"):
        Store(junk)


def test_plan_runs_history(tmp_path):
    with Store(tmp_path) as s:
        s.set_plan([("a", {"alpha": 0.5}), ("b", {"alpha": 1.0})])
        s.set_plan([("c", {"alpha": 2.0})])                     # replaced, not appended
        assert s.plan() == [{"position": 0, "key": "c", "factors": {"alpha": 2.0}}]
        rid = s.begin_run(study="st", source="[study]\n", backend="serial", n_workers=None)
        s.end_run(rid, status="done", summary={"rows": 1})
        (run,) = s.runs()
        assert run["status"] == "done" and run["summary"] == {"rows": 1}
        assert run["started"] <= run["ended"]
        s.add_history("opt", 1, {"alpha": 1.0}, {"objective": 2.0}, False, "k1")
        s.add_history("opt", 0, {"alpha": 0.5}, {"objective": 1.0}, True, "k0")
        s.add_history("opt", 0, {"alpha": 0.5}, {"objective": 1.0}, True, "k0")  # replayed
        h = s.history("opt")
        assert [e["index"] for e in h] == [0, 1] and h[0]["feasible"] and not h[1]["feasible"]
        assert h[1]["x"] == {"alpha": 1.0} and s.history_runs() == ["opt"]
        assert s.history("other") == []
        with pytest.raises(InputError, match="`index` must be an integer >= 0"):
            s.add_history("opt", -1, {}, {}, True, "k")


WRITER = textwrap.dedent("""
    import sys
    from flexkin.studies.store import Store
    s = Store(sys.argv[1])
    blob = "x" * 20000   # rows of some size, so that a kill lands inside a write
    for i in range(100000):
        s.put(f"k{i}", design="{}", result='{"rows": [], "pad": "%s"}' % blob, status="done",
              error=None, seconds=0.0)
        print(i, flush=True)   # after put returns: committed
""")


def test_sigkill_of_the_writer_loses_no_committed_row(tmp_path):
    """A writer killed by SIGKILL while writing: every row whose put had returned is
    there, the file passes the integrity check, and it can be written again."""
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path)],
                            stdout=subprocess.PIPE, text=True)
    committed = -1
    t0 = time.monotonic()
    while committed < 200 and time.monotonic() - t0 < 60:
        line = proc.stdout.readline()
        if not line:
            break
        committed = int(line)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert committed >= 200, "the writer did not get going"
    with Store(tmp_path) as s:
        assert s.integrity_check() == "ok"
        keys = s.keys()
        assert {f"k{i}" for i in range(committed + 1)} <= keys
        assert json.loads(s.get("k0")["result"])["rows"] == []
        _put(s, "after")
        assert "after" in s


def test_derived_results_are_stored_by_key_in_order_and_idempotent(tmp_path):
    with Store(tmp_path) as s:
        assert s.get_derived("f1") is None and s.derived_keys() == set()
        res = {"k": {"t13": 3.0, "t11": 1.0, "t12": 2.0}, "status": "done"}   # joint order
        s.put_derived("f1", kind="flexure", request={"a": 1}, result=res, seconds=1.5)
        s.put_derived("f1", kind="flexure", request={"a": 1}, result=res, seconds=1.5)
        s.put_derived("x1", kind="other", request=[], result=[1, 2], seconds=0.0)
        assert s.derived_keys() == {"f1", "x1"} and s.derived_keys("flexure") == {"f1"}
        got = s.get_derived("f1")
        assert got == {"kind": "flexure", "request": {"a": 1}, "result": res, "seconds": 1.5}
        assert list(got["result"]["k"]) == ["t13", "t11", "t12"]
        assert len(s) == 0                      # not evaluations: the study's rows unchanged
        with pytest.raises(InputError, match=r"`seconds` must be finite and >= 0, got -1"):
            s.put_derived("f2", kind="flexure", request={}, result={}, seconds=-1)
        with pytest.raises(InputTypeError, match=r"`result` must be JSON-serialisable"):
            s.put_derived("f2", kind="flexure", request={}, result={"x": float("nan")},
                          seconds=0.0)
        with pytest.raises(InputError, match=r"`kind` must be a non-empty str"):
            s.put_derived("f2", kind="", request={}, result={}, seconds=0.0)
        assert s.integrity_check() == "ok"
    with Store(tmp_path) as s:                  # reopened: still there
        assert s.get_derived("f1")["result"] == res

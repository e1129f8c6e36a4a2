"""A lock on a study's --out folder (issue 21): two runs into one folder cannot
clobber each other; a stale lock is taken over, said in one line; the lock is
gone when the run ends, however it ends."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import pytest

from ti_tendon import cli
from ti_tendon.artifacts import LOCK_NAME, lock_output_dir, release_output_locks
from ti_tendon.errors import UsageError


def run_cli(*argv, cwd):
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    env.pop("TI_TENDON_VERBOSE", None)
    return subprocess.run([sys.executable, "-m", "ti_tendon.cli", *map(str, argv)], cwd=cwd,
                          capture_output=True, text=True, env=env, timeout=600)


@pytest.fixture
def live_pid():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    yield child.pid
    child.kill()
    child.wait()


@pytest.fixture
def dead_pid():
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def write_lock(folder, pid, command="ti-tendon study sensitivity"):
    folder.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"pid": pid, "host": socket.gethostname(), "command": command,
                       "started": "2026-01-01T00:00:00+0000"})
    (folder / LOCK_NAME).write_text(text)
    return text


@pytest.mark.parametrize("argv", [
    ["study", "sensitivity"],
    ["study", "robustness", "--samples", "1"],
    ["infer", "a", "--tests", "random", "--n-tests", "1"],
    ["explore", "a", "--runs", "1", "--tests", "1"],
], ids=lambda a: "-".join(a[:2]))
def test_a_folder_in_use_is_refused_in_one_line_exit_2(tmp_path, live_pid, argv):
    out = tmp_path / "out"
    text = write_lock(out, live_pid)
    p = run_cli(*argv, "--out", "out", cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("ti-tendon: "), p.stderr
    assert f"pid {live_pid}" in lines[0] and "in use" in lines[0] and "out" in lines[0]
    assert p.stdout == ""
    assert (out / LOCK_NAME).read_text() == text          # the running one's lock is kept
    assert sorted(os.listdir(out)) == [LOCK_NAME]


def test_a_stale_lock_is_taken_over_said_so_and_gone_after_the_run(tmp_path, dead_pid):
    """A tiny infer run (1 random test, target a) into a folder a dead process locked."""
    out = tmp_path / "out"
    write_lock(out, dead_pid, command="ti-tendon infer a")
    p = run_cli("infer", "a", "--tests", "random", "--n-tests", "1", "--seed", "1",
                "--out", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    stale = [ln for ln in p.stderr.splitlines() if "stale lock" in ln]
    assert len(stale) == 1 and f"pid {dead_pid}" in stale[0] and "taking over" in stale[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["units"]["tests"].startswith("N") and summary["units"]["wall_seconds"] == "s"
    assert not (out / LOCK_NAME).exists()


def test_lock_names_this_run_and_a_second_process_is_refused(tmp_path):
    out = tmp_path / "new" / "out"
    path = lock_output_dir(out, command="ti-tendon test")
    try:
        info = json.loads(path.read_text())
        assert info["pid"] == os.getpid() and info["host"] == socket.gethostname()
        assert info["command"] == "ti-tendon test" and info["started"]
        assert lock_output_dir(out) == path                 # again in this process: kept
        probe = ("import sys; from ti_tendon.artifacts import lock_output_dir\n"
                 "from ti_tendon.errors import UsageError\n"
                 f"try: lock_output_dir({str(out)!r})\n"
                 "except UsageError as e: print(e); sys.exit(2)\n")
        p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                           env=dict(os.environ, TI_SKIP_VERSION_CHECK="ON"), timeout=120)
        assert p.returncode == 2 and f"pid {os.getpid()}" in p.stdout, (p.stdout, p.stderr)
    finally:
        release_output_locks()
    assert not path.exists()
    assert not (tmp_path / "new").exists()           # the folders it made, left empty: removed


def test_lock_of_another_host_is_not_taken_over(tmp_path):
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": 1, "host": "elsewhere.invalid"}))
    with pytest.raises(UsageError, match="another host"):
        lock_output_dir(tmp_path)
    assert (tmp_path / LOCK_NAME).exists()


@pytest.mark.parametrize("raised, rc", [(KeyboardInterrupt, 130), (UsageError("bad"), 2)])
def test_lock_is_released_on_ctrl_c_and_errors(tmp_path, monkeypatch, capsys, raised, rc):
    from ti_tendon.studies import planar_ga

    seen = {}

    def run(*a, out, **kw):
        seen["lock"] = (out and os.path.exists(os.path.join(out, LOCK_NAME)))
        (tmp_path / "out" / "partial.txt").write_text("x")
        raise raised

    monkeypatch.setattr(planar_ga, "run", run)
    assert cli.main(["infer", "a", "--tests", "random", "--n-tests", "1",
                     "--out", str(tmp_path / "out")]) == rc
    assert seen["lock"]                              # held while the study ran...
    assert not (tmp_path / "out" / LOCK_NAME).exists()      # ...and gone after
    assert (tmp_path / "out" / "partial.txt").exists()
    capsys.readouterr()

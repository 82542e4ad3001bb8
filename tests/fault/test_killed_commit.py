"""A --force run's commit into an output folder, killed (SIGKILL) after each of its file-system steps.

A driver process writes an earlier run's results into one folder per kill point, then forks a child
that replaces them (``OutputFolder(force=True)`` and ``commit``) and kills itself right after the
k-th step of the commit (a rename, unlink, rmdir, mkdir or chmod), for k = 0, 1, ... until a child
finishes. The next run into each folder must find either the complete earlier results or the
complete new ones, never a mix, with the user's own file as it was and no bookkeeping left.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from oct6d.outputs import MANIFEST, OutputFolder, OutputFolderError

ROOT = Path(__file__).resolve().parents[2]

OLD = {"plan.json": "first", "report/index.html": "first", "report/data/a.bin": "first", "old_only.json": "first"}
NEW = {"plan.json": "second", "report/index.html": "second", "report/data/b.bin": "second", "new_only.json": "second"}
USER = {"notes.txt": "mine"}

DRIVER = """
import json, os, signal, sys
from pathlib import Path
from oct6d.outputs import OutputFolder

root, old, new, user = Path(sys.argv[1]), *map(json.loads, sys.argv[2:5])
STEPS = ("replace", "rename", "unlink", "remove", "rmdir", "mkdir", "chmod")
original = {name: getattr(os, name) for name in STEPS}
armed = {"left": None}

def counted(name):
    def step(*args, **kwargs):
        result = original[name](*args, **kwargs)
        if armed["left"] is not None:
            if armed["left"] == 0:
                os.write(1, (name + " " + " ".join(map(str, args)) + "\\n").encode())
                os.kill(os.getpid(), signal.SIGKILL)
            armed["left"] -= 1
        return result
    return step

def write(folder, files):
    for rel, text in files.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_text(text)

def commit_killed_after(out, k):
    for name in STEPS:
        setattr(os, name, counted(name))
    with OutputFolder(out, "--out", force=True) as folder:
        write(folder.staging, new)
        armed["left"] = k
        folder.commit()
        armed["left"] = None
    os._exit(0)

for k in range(200):
    out = root / str(k)
    with OutputFolder(out, "--out") as folder:
        write(folder.staging, old)
        folder.commit()
    write(out, user)
    os.write(1, f"{k}\\t".encode())
    pid = os.fork()
    if pid == 0:
        commit_killed_after(out, k)
    status = os.waitpid(pid, 0)[1]
    if not os.WIFSIGNALED(status):
        os.write(1, b"finished\\n")
        break
    assert os.WTERMSIG(status) == signal.SIGKILL, status
"""


def _files(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_text() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """{kill point k: (output folder, the step the child was killed after)}; the last k finished its commit."""
    root = tmp_path_factory.mktemp("killed_commit")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", DRIVER, str(root), *map(json.dumps, (OLD, NEW, USER))], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = [line.split("\t") for line in r.stdout.splitlines()]
    assert lines[-1][1] == "finished" and len(lines) > 5, r.stdout
    return {int(k): (root / k, step) for k, step in lines}


def _after_the_next_run(out: Path) -> str:
    """What the next run (without --force, so refused) leaves: "old", "new", or what is wrong."""
    try:
        with OutputFolder(out, "--out"):
            refusal = "not refused; "
    except OutputFolderError as e:
        refusal = "" if "already holds the results" in str(e) else f"refused as {str(e).split(': ', 1)[-1][:40]!r}; "
    files = {rel: text for rel, text in _files(out).items() if not rel.startswith(".")}
    manifest = json.loads((out / MANIFEST).read_text())
    left = sorted(set(os.listdir(out)) - {".oct6d.lock", MANIFEST} - {rel.split("/")[0] for rel in files})
    outcome = next((name for name, f in (("old", OLD), ("new", NEW)) if files == {**f, **USER}), None)
    if outcome is None:
        return f"{refusal}a mix: {sorted(files)}"
    owned = sorted({rel.split("/")[0] for rel in (OLD if outcome == "old" else NEW)})
    if manifest["state"] != "complete" or sorted(manifest["files"]) != owned:
        return f"{refusal}{outcome} files, but the manifest says {manifest['state']} {manifest['files']}"
    if left:
        return f"{refusal}{outcome} files and the leftovers {left}"
    return refusal + outcome


def test_a_commit_killed_after_any_step_leaves_the_old_or_the_new_results_never_a_mix(killed):
    outcomes = {k: _after_the_next_run(out) for k, (out, _) in sorted(killed.items())}
    wrong = [f"killed after step {k} ({killed[k][1].split()[0]} {Path(killed[k][1].split()[1]).name}): {v}" for k, v in outcomes.items() if v not in ("old", "new")]
    assert not wrong, "\n".join(wrong)
    assert outcomes[0] == "old" and outcomes[max(outcomes)] == "new"
    flips = [k for k in outcomes if k and outcomes[k] != outcomes[k - 1]]
    assert len(flips) == 1, outcomes  # old up to one step of the commit, new from that step on


def test_a_force_run_after_a_killed_commit_replaces_the_results_and_keeps_the_users_file(killed):
    for k, (out, step) in sorted(killed.items()):
        with OutputFolder(out, "--out", force=True) as folder:
            (folder.staging / "plan.json").write_text("third")
            folder.commit()
        assert sorted(os.listdir(out)) == sorted([".oct6d.lock", MANIFEST, "plan.json", *USER]), (k, step)
        assert (out / "plan.json").read_text() == "third" and (out / "notes.txt").read_text() == "mine"

"""A folder written as a whole (robots.files.atomic_directory) and killed at each step of the swap."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from robots.errors import Oct6dInputError
from robots.files import atomic_directory

ROOT = Path(__file__).resolve().parents[2]

# Replaces ``out`` (holding plan.json = "first") with a folder holding plan.json = "second", and
# kills itself with SIGKILL at the named step: while writing into the staging folder, right after
# the old folder was renamed aside, or right after the new one was renamed into place.
WRITER = """
import os, signal, sys
from pathlib import Path
import robots.files as files

out, step = Path(sys.argv[1]), sys.argv[2]
rename = os.replace

def replace(src, dst):
    rename(src, dst)
    aside = Path(dst).name.startswith(f".{out.name}.old-")
    if (step == "aside" and aside) or (step == "in place" and Path(dst) == out):
        os.kill(os.getpid(), signal.SIGKILL)

files.os.replace = replace
with files.atomic_directory(out, replace=True) as tmp:
    (tmp / "plan.json").write_text("second")
    if step == "staging":
        os.kill(os.getpid(), signal.SIGKILL)
"""


def _killed_replacement(out: Path, step: str) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", WRITER, str(out), step], env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == -signal.SIGKILL, r.stderr


# step -> (what the killed run left at out, the contents out holds after the next run puts it right)
STEPS = {"staging": ("first", "first"), "aside": (None, "first"), "in place": ("second", "second")}
LEFT_BESIDE = {"staging": [".bundle.tmp"], "aside": [".bundle.old", ".bundle.tmp"], "in place": [".bundle.old"]}


@pytest.mark.parametrize("step", sorted(STEPS))
def test_a_folder_replacement_killed_at_any_step_loses_nothing_and_leaves_nothing(tmp_path, step):
    out = tmp_path / "bundle"
    out.mkdir()
    (out / "plan.json").write_text("first")
    _killed_replacement(out, step)
    left, recovered = STEPS[step]
    assert ((out / "plan.json").read_text() if out.exists() else None) == left
    beside = {p.name.split("-")[0]: p for p in tmp_path.iterdir() if p != out}
    assert sorted(beside) == LEFT_BESIDE[step]  # what the kill left beside out
    if ".bundle.old" in beside:
        assert (beside[".bundle.old"] / "plan.json").read_text() == "first"

    with pytest.raises(Oct6dInputError, match="already holds files"):  # the next run, without replace
        with atomic_directory(out):
            pass
    assert (out / "plan.json").read_text() == recovered  # the earlier folder is back, or the complete new one stays
    assert os.listdir(tmp_path) == ["bundle"]

    with atomic_directory(out, replace=True) as tmp:  # and a replacing run replaces them
        (tmp / "plan.json").write_text("third")
    assert (out / "plan.json").read_text() == "third"
    assert os.listdir(tmp_path) == ["bundle"]

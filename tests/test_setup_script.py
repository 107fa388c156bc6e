"""scripts/setup against a fake Python (no pip, no network, ~50 ms a run): it installs on the first run, skips
the install while pyproject.toml and the venv's Python are unchanged, and installs again after a change, a
failed or interrupted install, or when the install no longer looks whole."""

from __future__ import annotations

import os
import shutil
import subprocess
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The venv's python: answers the probe (-c) with its identity and the exit code in state/healthy, logs pip
#: calls to state/pip.log and exits with state/pip_rc (a successful `pip install -e` makes the install whole).
FAKE_VENV_PYTHON = """\
#!/usr/bin/env bash
state="$(dirname "$0")/../../state"
if [ "$1" = "-c" ]; then
  echo "fake 3.11.0"
  echo "$0"
  exit "$(cat "$state/healthy")"
fi
if [ "$1 $2" = "-m pip" ]; then
  shift 2
  echo "$*" >> "$state/pip.log"
  rc="$(cat "$state/pip_rc")"
  if [ "$rc" = 0 ] && [ "${*: -1}" = ".[dev]" ]; then echo 0 > "$state/healthy"; fi
  exit "$rc"
fi
exit 99
"""
#: The base python: `-m venv [--clear] .venv` makes a venv holding the fake venv python.
FAKE_BASE_PYTHON = """\
#!/usr/bin/env bash
[ "$1 $2" = "-m venv" ] || exit 98
echo "venv $*" >> state/venv.log
mkdir -p .venv/bin
cp "$(dirname "$0")/venv-python" .venv/bin/python
chmod +x .venv/bin/python
echo 3 > state/healthy
"""


class Tree:
    """A throwaway copy of the repository's set-up: scripts/setup, pyproject.toml, the fakes, their state."""

    def __init__(self, root: Path) -> None:
        self.root = root
        (root / "scripts").mkdir()
        shutil.copy(ROOT / "scripts" / "setup", root / "scripts" / "setup")
        shutil.copy(ROOT / "pyproject.toml", root / "pyproject.toml")
        (root / "state").mkdir()
        (root / "state" / "pip_rc").write_text("0\n")
        fakes = root / "fakes"
        fakes.mkdir()
        for name, text in (("python", FAKE_BASE_PYTHON), ("venv-python", FAKE_VENV_PYTHON)):
            (fakes / name).write_text(text)
            (fakes / name).chmod(0o755)

    def setup(self) -> subprocess.CompletedProcess:
        env = dict(os.environ, PYTHON=str(self.root / "fakes" / "python"))
        return subprocess.run(["bash", "scripts/setup"], cwd=self.root, env=env, capture_output=True, text=True,
                              timeout=30)

    def pip_calls(self) -> list[str]:
        log = self.root / "state" / "pip.log"
        return log.read_text().splitlines() if log.exists() else []

    def venvs(self) -> list[str]:
        log = self.root / "state" / "venv.log"
        return log.read_text().splitlines() if log.exists() else []

    @property
    def stamp(self) -> Path:
        return self.root / ".venv" / ".setup-stamp"


INSTALL = ["install --quiet --upgrade pip", "install --quiet -e .[dev]"]


@pytest.fixture
def tree(tmp_path):
    return Tree(tmp_path)


def test_first_run_makes_the_venv_and_installs_then_a_second_run_skips(tree):
    first = tree.setup()
    assert first.returncode == 0, first.stderr
    assert tree.venvs() == ["venv -m venv .venv"] and tree.pip_calls() == INSTALL and tree.stamp.exists()
    second = tree.setup()
    assert second.returncode == 0, second.stderr
    assert tree.pip_calls() == INSTALL, "installed again with nothing changed"
    assert "up to date" in second.stdout and tree.venvs() == ["venv -m venv .venv"]


def test_a_changed_pyproject_reinstalls_a_touched_one_does_not(tree):
    assert tree.setup().returncode == 0
    pyproject = tree.root / "pyproject.toml"
    pyproject.touch()
    assert tree.setup().returncode == 0 and tree.pip_calls() == INSTALL, "a touch alone reinstalled"
    pyproject.write_text(pyproject.read_text() + "# a new dependency\n")
    assert tree.setup().returncode == 0 and tree.pip_calls() == INSTALL * 2
    assert tree.setup().returncode == 0 and tree.pip_calls() == INSTALL * 2


def test_a_failed_install_writes_no_stamp_and_the_next_run_installs(tree):
    (tree.root / "state" / "pip_rc").write_text("1\n")
    failed = tree.setup()
    assert failed.returncode != 0 and not tree.stamp.exists()
    (tree.root / "state" / "pip_rc").write_text("0\n")
    assert tree.setup().returncode == 0 and tree.stamp.exists()
    assert tree.pip_calls() == ["install --quiet --upgrade pip"] + INSTALL


def test_an_install_that_no_longer_looks_whole_is_redone(tree):
    assert tree.setup().returncode == 0
    (tree.root / "state" / "healthy").write_text("3\n")  # e.g. a package uninstalled behind its back
    assert tree.setup().returncode == 0 and tree.pip_calls() == INSTALL * 2
    assert tree.setup().returncode == 0 and tree.pip_calls() == INSTALL * 2


def test_a_venv_whose_python_does_not_run_is_made_anew(tree):
    assert tree.setup().returncode == 0
    (tree.root / ".venv" / "bin" / "python").write_text(textwrap.dedent("""\
        #!/usr/bin/env bash
        exit 127
        """))
    assert tree.setup().returncode == 0
    assert tree.venvs() == ["venv -m venv .venv", "venv -m venv --clear .venv"]
    assert tree.pip_calls() == INSTALL * 2 and tree.stamp.exists()

"""The lock files (requirements/*.lock, written by scripts/lock.sh) against pyproject.toml, and the
environment the tests run in against the lock."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from lock_sync import canonical, read_lock  # noqa: E402

MAIN = ROOT / "requirements" / "main.lock"
TEST = ROOT / "requirements" / "test.lock"


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _applies(req: Requirement, extra: str = "") -> bool:
    return req.marker is None or req.marker.evaluate({"python_version": "3.11", "extra": extra})


def test_every_pin_has_hashes_and_the_header_names_the_python() -> None:
    for lock in (MAIN, TEST):
        text = lock.read_text()
        assert "for CPython 3.11" in text.splitlines()[0]
        blocks = re.split(r"\n(?=[a-z0-9])", text.split("\n", 2)[2])
        pins = [b for b in blocks if "==" in b.split("\n", 1)[0]]
        assert len(pins) == len(read_lock(str(lock)))
        for b in pins:
            assert "--hash=sha256:" in b, f"{lock.name}: {b.splitlines()[0]} has no hash"


def test_the_test_lock_holds_the_main_lock_at_the_same_versions() -> None:
    main, test = read_lock(str(MAIN)), read_lock(str(TEST))
    assert {n: test.get(n) for n in main} == main


@pytest.mark.parametrize("lock, extras", [(MAIN, ("",)), (TEST, ("", "dev", "cluster"))])
def test_the_lock_satisfies_pyproject_ranges(lock: Path, extras: tuple[str, ...]) -> None:
    pins = read_lock(str(lock))
    project = _project()
    wanted = [(Requirement(r), "") for r in project["dependencies"]]
    for extra in extras[1:]:
        wanted += [(Requirement(r), extra) for r in project["optional-dependencies"][extra]]
    for req, extra in wanted:
        if not _applies(req, extra):
            continue
        name = canonical(req.name)
        assert name in pins, f"{req} is not in {lock.name}"
        within = req.specifier.contains(pins[name], prereleases=True)
        assert within, f"{lock.name} pins {name} {pins[name]}, outside {req}"


def test_the_build_tools_are_locked() -> None:
    for lock in (MAIN, TEST):
        assert {"pip", "setuptools", "wheel"} <= set(read_lock(str(lock)))


@pytest.mark.skipif(os.environ.get("VISIONSYNC_UNLOCKED") == "1",
                    reason="the unlocked environment of scripts/test.sh --latest (newest releases)")
def test_this_environment_is_the_test_lock() -> None:
    """What scripts/install.sh (LOCK=test) leaves: ``pip freeze`` equal to the lock, the checkout
    (editable) aside. Asked of a fresh interpreter: Ray puts its bundled packages on ``sys.path``."""
    done = subprocess.run([sys.executable, "-m", "pip", "freeze", "--all", "--exclude-editable",
                           "--disable-pip-version-check"], capture_output=True, text=True, check=True)
    frozen = dict(line.split("==", 1) for line in done.stdout.splitlines() if "==" in line)
    installed = {canonical(name): version for name, version in frozen.items()}
    installed.pop("visionsync", None)
    assert installed == read_lock(str(TEST))


def test_lock_sync_reports_a_difference(tmp_path: Path) -> None:
    lock = tmp_path / "x.lock"
    lock.write_text("numpy==0.0.1 \\\n    --hash=sha256:00\n")
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "lock_sync.py"), "--check", str(lock)],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 1
    assert f"numpy {metadata.version('numpy')} (locked 0.0.1)" in done.stderr


def test_the_latest_lane_runs_pytest_unlocked(tmp_path: Path) -> None:
    """``scripts/test.sh --latest`` gives pytest itself ``VISIONSYNC_UNLOCKED=1`` (not the install
    alone), so the lock test above skips with its reason there instead of failing by construction.
    Run against stubs: an install that does nothing and a ``.venv-latest`` python that reports."""
    (tmp_path / "scripts").mkdir()
    (tmp_path / "scripts" / "test.sh").write_text((ROOT / "scripts" / "test.sh").read_text())
    (tmp_path / "scripts" / "install.sh").write_text('echo "install UNLOCKED=$VISIONSYNC_UNLOCKED"\n')
    python = tmp_path / ".venv-latest" / "bin" / "python"
    python.parent.mkdir(parents=True)
    python.write_text('#!/bin/sh\n[ "$2" = pip ] && echo "numpy==9.9"\n'
                      '[ "$2" = pytest ] && echo "pytest UNLOCKED=$VISIONSYNC_UNLOCKED $*"\nexit 0\n')
    python.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if k != "VISIONSYNC_UNLOCKED"}
    done = subprocess.run(["bash", str(tmp_path / "scripts" / "test.sh"), "--latest", "-k", "lock"],
                          capture_output=True, text=True, env=env, check=False, timeout=60)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[:2] == ["install UNLOCKED=1", "newest releases: numpy==9.9"]
    assert "pytest UNLOCKED=1 -m pytest -n auto -m not slow -k lock" in lines


def test_every_folder_of_package_data_is_a_declared_package() -> None:
    """setuptools warns on every install about a folder of data inside a package that is not a
    package of its own ("Package 'visionsync._data.scenes.textures' is absent from the `packages`
    configuration"): every folder that holds data is declared, and no pattern reaches into a
    subfolder."""
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    packages, dirs, data = set(tool["packages"]), tool["package-dir"], tool["package-data"]
    assert not [p for pats in data.values() for p in pats if "/" in p]
    for package, folder in dirs.items():
        for sub in sorted(p for p in (ROOT / folder).rglob("*") if p.is_dir() and any(p.iterdir())):
            if sub.name == "__pycache__":
                continue
            name = package + "." + ".".join(sub.relative_to(ROOT / folder).parts)
            assert name in packages and name in data, f"{sub.relative_to(ROOT)} holds data: declare {name}"

"""requirements.lock against pyproject.toml and the installed environment.

The lock (``make lock``, pip-tools) pins the whole environment of ``make run`` / ``make test``; the
ranges in pyproject.toml are for people who install the package into an environment of their own.
These tests fail when the two disagree, so a dependency changed in one place only cannot land.
Versions are compared with ``packaging``, the library pip itself uses for PEP 440 specifiers.
"""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
LOCK_TEXT = (ROOT / "requirements.lock").read_text(encoding="utf-8")
# One entry: "name==version \" then its --hash lines, then "# via ..." annotation lines.
ENTRY = re.compile(
    r"^(?P<name>[A-Za-z0-9._-]+)==(?P<version>[^\s\\]+)[^\n]*(?P<body>(?:\n[ \t]+.*)*)", re.M
)


def _requirements() -> list[Requirement]:
    project = PYPROJECT["project"]
    extras = project["optional-dependencies"]
    return [Requirement(r) for r in (*project["dependencies"], *extras["test"], *extras["lint"])]


def _lock() -> dict[str, tuple[Version, str]]:
    return {
        canonicalize_name(m["name"]): (Version(m["version"]), m["body"])
        for m in ENTRY.finditer(LOCK_TEXT)
    }


LOCK = _lock()


def test_every_lock_entry_is_pinned_with_hashes():
    assert len(LOCK) > 20
    pins = re.findall(r"^[A-Za-z0-9._-]+\S*", LOCK_TEXT, flags=re.M)
    assert len(pins) == len(LOCK), "every requirement line of the lock is an exact == pin"
    unhashed = sorted(name for name, (_, body) in LOCK.items() if "--hash=sha256:" not in body)
    assert not unhashed


@pytest.mark.parametrize("requirement", _requirements(), ids=str)
def test_pyproject_ranges_admit_the_locked_versions(requirement):
    name = canonicalize_name(requirement.name)
    assert name in LOCK, f"{requirement.name} is in pyproject.toml but not in the lock: make lock"
    version, _ = LOCK[name]
    assert requirement.specifier.contains(version, prereleases=True), (
        f"the lock pins {name}=={version}, outside pyproject's {requirement}: make lock"
    )


def test_the_lock_lists_exactly_pyprojects_direct_dependencies():
    direct = {name for name, (_, body) in LOCK.items() if "ap (pyproject.toml)" in body}
    assert direct == {canonicalize_name(r.name) for r in _requirements()}


def test_torch_is_locked_to_its_cpu_build():
    version, _ = LOCK["torch"]
    assert version.local == "cpu"


def test_the_environment_running_these_tests_is_the_lock():
    installed = {
        canonicalize_name(d.metadata["Name"]): Version(d.version) for d in metadata.distributions()
    }
    differ = {
        name: (str(installed.get(name)), str(version))
        for name, (version, _) in LOCK.items()
        if installed.get(name) != version
    }
    assert not differ, f"installed vs locked: {differ} (make test installs from the lock)"

"""The environment comes from the lock, and the lock is not stale against pyproject.toml."""

import re
import tomllib
from importlib import metadata

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from petlab.paths import ROOT

LOCK = ROOT / "environment.lock"


def _pins():
    pins = {}
    for line in LOCK.read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.\-]+)==([^\s\\;]+)", line)
        if m:
            pins[canonicalize_name(m.group(1))] = m.group(2)
    return pins


def test_lock_has_hashes_and_its_generating_command():
    text = LOCK.read_text()
    assert "uv pip compile pyproject.toml --all-extras --generate-hashes" in text.splitlines()[1]
    pins = _pins()
    assert len(pins) > 50
    assert text.count("--hash=sha256:") >= len(pins)


def test_every_declared_dependency_is_locked_within_its_specifier():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in project.get("optional-dependencies", {}).values():
        reqs += extra
    pins = _pins()
    stale = []
    for spec in reqs:
        r = Requirement(spec)
        name = canonicalize_name(r.name)
        if name not in pins or not r.specifier.contains(pins[name], prereleases=True):
            stale.append(f"{spec} (locked: {pins.get(name)})")
    assert not stale, f"environment.lock is stale, run `make lock`: {stale}"


def test_installed_versions_are_the_locked_ones():
    wrong = []
    for name, version in _pins().items():
        try:
            got = metadata.version(name)
        except metadata.PackageNotFoundError:
            wrong.append(f"{name} missing")
            continue
        if got != version:
            wrong.append(f"{name} {got} != {version}")
    assert not wrong, f"the environment does not come from environment.lock: {wrong[:10]}"

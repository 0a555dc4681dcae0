"""requirements.lock covers every requirement, at the pinned versions, each with a hash,
and the venv holds exactly those versions."""

from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

import pytest

from jointctl_ros.paths import SOURCE_ROOT

# Each direct pin of requirements*.txt and interfaces/requirements.txt is in the lock at the
# same version, and every package in it carries the hash of at least one of its files.

LOCK = SOURCE_ROOT / "requirements.lock"
#: ``name[extras]==version`` of a requirements file (extras are resolved into the lock)
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(?:\[[^\]]*\])?==(\S+)$")
#: one package of the lock: ``name==version``, then its ``--hash=sha256:...`` options
ENTRY = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)((?:\s+--hash=sha256:[0-9a-f]{64})*)$")


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def requirement_files() -> list[Path]:
    return [
        *sorted(SOURCE_ROOT.glob("requirements*.txt")),
        SOURCE_ROOT / "interfaces/requirements.txt",
    ]


def direct_pins(path: Path) -> dict[str, str]:
    pins = {}
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or line.startswith("-r "):
            continue
        match = PIN.match(line)
        assert match, f"{path.name}: {raw!r} is not a name==version pin"
        pins[canonical(match[1])] = match[2]
    return pins


def locked() -> dict[str, tuple[str, int]]:
    """name -> (version, number of hashes), from the lock's logical lines."""
    entries = {}
    text = LOCK.read_text().replace("\\\n", " ")
    for line in text.splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        match = ENTRY.match(line)
        assert match, f"requirements.lock: {line[:80]!r} is not a pin with hashes"
        entries[canonical(match[1])] = (match[2], match[3].count("--hash="))
    return entries


@pytest.mark.parametrize("path", requirement_files(), ids=lambda p: str(p.relative_to(SOURCE_ROOT)))
def test_every_direct_pin_is_locked_at_its_version_with_a_hash(path: Path) -> None:
    lock = locked()
    for name, version in direct_pins(path).items():
        assert name in lock, f"{path.name} pins {name}, which requirements.lock lacks: make lock"
        assert lock[name][0] == version, (
            f"{path.name} pins {name}=={version}, requirements.lock has {lock[name][0]}: make lock"
        )


def test_every_locked_package_has_a_hash() -> None:
    lock = locked()
    assert len(lock) > 50, "requirements.lock lists too few packages to be the transitive set"
    unhashed = sorted(name for name, (_v, hashes) in lock.items() if hashes == 0)
    assert not unhashed, f"locked without a hash: {', '.join(unhashed)}"


def test_the_venv_holds_the_locked_versions() -> None:
    """What `make venv` installed is the lock (a stale .venv: run `make venv`)."""
    wrong = []
    for name, (version, _hashes) in locked().items():
        try:
            installed = metadata.version(name)
        except metadata.PackageNotFoundError:
            installed = "missing"
        if installed != version:
            wrong.append(f"{name} {installed} (locked {version})")
    assert not wrong, "the venv differs from requirements.lock: " + ", ".join(wrong)


def test_make_venv_installs_the_lock_with_hashes_required() -> None:
    makefile = (SOURCE_ROOT / "Makefile").read_text()
    assert "LOCK := requirements.lock" in makefile
    assert re.search(r"--require-hashes --no-build-isolation -r \$\(LOCK\)", makefile)
    assert not re.search(r"pip install.*-r requirements", makefile), "an unhashed install"

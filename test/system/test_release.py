"""Release check: ``python -m build`` makes an sdist and a wheel that a user can install."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest

import jointctl_ros
from jointctl_ros.paths import SOURCE_ROOT as REPO
from test.support.processes import build_priority

# The build runs on a copy of the files git would ship (tracked, or new and not ignored), so
# nothing is written into the repository and a file missing from git shows up here. Without
# ``--sdist``/``--wheel`` the wheel is built from the unpacked sdist, so a file the sdist
# lacks also breaks the wheel. The wheel is installed without its dependencies into a fresh
# virtual environment that finds the pinned dependencies in the project's .venv (a ``.pth``
# file), and its ``controller`` runs from there.

#: one worker for the module, so its build (a module fixture) is made once
pytestmark = pytest.mark.xdist_group("release")

PACKAGE = "jointctl_ros"
SHIPPED = ("LICENSE", "CHANGELOG.rst", "package.xml", "resource/jointctl_ros")


def shipped_files() -> list[str]:
    """Files a release is made of: tracked or new and not ignored, and present."""
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
        cwd=REPO,
        capture_output=True,
        check=True,
        timeout=60,
    ).stdout.decode()
    return [name for name in out.split("\0") if name and (REPO / name).is_file()]


def run(cmd: list[str], cwd: Path, timeout: float = 120, **env: str) -> str:
    result = subprocess.run(
        cmd,
        cwd=cwd,
        env=dict(os.environ, **env),
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=build_priority,
    )
    assert result.returncode == 0, f"{cmd} failed:\n{result.stdout}\n{result.stderr}"
    return result.stdout


@pytest.fixture(scope="module")
def dist(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The folder with the built sdist and wheel."""
    if shutil.which("git") is None:
        pytest.skip("git is needed to know which files a release ships")
    tmp = tmp_path_factory.mktemp("release")
    src = tmp / "src"
    for name in shipped_files():
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, src / name)
    # --no-isolation: the pinned setuptools and wheel of .venv build it, offline.
    run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(tmp / "dist")], src)
    return tmp / "dist"


def test_sdist_carries_licence_changelog_and_ros_files(dist: Path) -> None:
    [sdist] = dist.glob(f"{PACKAGE}-{jointctl_ros.__version__}.tar.gz")
    with tarfile.open(sdist) as tar:
        top = f"{PACKAGE}-{jointctl_ros.__version__}/"
        names = {m.name.removeprefix(top) for m in tar.getmembers()}
    missing = [name for name in SHIPPED if name not in names]
    configs = {f"config/{p.name}" for p in (REPO / "config").glob("*.yaml")}
    assert configs, "no config/*.yaml in the repository"
    missing += sorted(configs - names)
    assert not missing, f"the sdist lacks {missing}"


def test_wheel_installs_into_a_fresh_venv_and_runs(dist: Path, tmp_path: Path) -> None:
    version = jointctl_ros.__version__
    [wheel] = dist.glob(f"{PACKAGE}-{version}-py3-none-any.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
    assert any(
        n.startswith(f"{PACKAGE}-{version}.dist-info/") and n.endswith("LICENSE") for n in names
    ), "the wheel carries no LICENSE"
    assert f"{PACKAGE}-{version}.data/data/share/{PACKAGE}/package.xml" in names

    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path)
    py = venv / "bin" / "python"
    site = Path(
        run(
            [str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], tmp_path
        ).strip()
    )
    # addsitedir, not a bare path line: the dependency wheels' own .pth files must run
    # (pinocchio's cmeel paths, the ROS wheels' bootstrap, already done in this
    # environment). The fresh site-packages stays first on sys.path, so the installed
    # copy of this package wins over the editable one of .venv.
    project_site = sysconfig.get_path("purelib")
    (site / "project_deps.pth").write_text(f"import site; site.addsitedir({project_site!r})\n")
    run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(py),
            "install",
            "--no-deps",
            "--no-index",
            "--quiet",
            "--disable-pip-version-check",
            str(wheel),
        ],
        tmp_path,
        timeout=240,
    )

    where = run(
        [str(py), "-c", "import jointctl_ros, sim_bridge; print(jointctl_ros.__file__)"],
        tmp_path,
    )
    assert Path(where.strip()).is_relative_to(site), f"imported from {where.strip()}"
    help_text = run([str(venv / "bin" / "controller"), "--help"], tmp_path)
    assert "joint_space_controller" in help_text and "pd_gravity.kp" in help_text
    for script in ("controller", "sim_bridge", "bringup"):
        out = run([str(venv / "bin" / script), "--version"], tmp_path)
        assert out.strip().splitlines()[-1] == f"jointctl_ros {version}"
    # The configs come with the wheel and bringup finds them in the venv's share/.
    config = run(
        [str(py), "-c", "from jointctl_ros.apps.bringup import config_dir; print(config_dir())"],
        tmp_path,
    )
    assert Path(config.strip()).resolve() == (venv / "share" / PACKAGE / "config").resolve()
    assert (venv / "share" / PACKAGE / "config" / "iiwa.yaml").is_file()
    # So do the robot records, and the registry reads them there.
    params = run(
        [
            str(py),
            "-c",
            "from jointctl_ros.core import robots; print(robots.robot('panda').params)",
        ],
        tmp_path,
    )
    assert Path(params.strip()) == (venv / "share" / PACKAGE / "config" / "panda.yaml").resolve()

"""The wheel ships the models: build it, install it into a folder, load the robot from there."""

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

LOAD = textwrap.dedent(
    """
    import json, sys
    import slopebal_drake
    from slopebal_drake.paths import models_dir
    from slopebal_drake.robot import model
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 1e-3)
    from pydrake.multibody.parsing import Parser
    from slopebal_drake.paths import configure_parser
    parser = Parser(plant)
    configure_parser(parser)
    (robot,) = parser.AddModels(url=model.robot_url("series_elastic"))
    plant.Finalize()
    print(json.dumps({
        "package": slopebal_drake.__file__,
        "models": str(models_dir()),
        "resolved": parser.package_map().GetPath("coman_like"),
        "actuators": plant.num_actuators(),
        "bodies": plant.num_bodies(),
    }))
    """
)


def _run(cmd, **kw):
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """Copy the sources, build the wheel (--no-deps), install it with --target."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("slopebal_drake", "models"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    dist = tmp / "dist"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    build = _run([*pip, "wheel", "--no-deps", "-w", str(dist), str(src)])
    if build.returncode != 0:  # offline: build with this environment's setuptools
        build = _run(
            [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(dist), str(src)]
        )
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = dist.glob("slopebal_drake-*.whl")
    target = tmp / "target"
    inst = _run([*pip, "install", "--no-deps", "--target", str(target), str(wheel)])
    assert inst.returncode == 0, inst.stderr[-2000:]
    return target


def test_wheel_contains_models_and_package_xml(installed):
    models = installed / "slopebal_drake" / "models"
    for name in ("package.xml", "coman_like.urdf", "coman_like_rigid.urdf"):
        assert (models / name).is_file()
    assert (models / "coman_like.urdf").read_text() == (
        ROOT / "models" / "coman_like.urdf"
    ).read_text()


def test_robot_loads_from_installed_copy_via_package_url(installed, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(installed)}
    proc = _run([sys.executable, "-c", LOAD], cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    import json

    info = json.loads(proc.stdout.strip().splitlines()[-1])
    root = str(installed.resolve())
    assert info["package"].startswith(root)
    assert Path(info["models"]).resolve() == (installed / "slopebal_drake" / "models").resolve()
    assert Path(info["resolved"]).resolve() == (installed / "slopebal_drake" / "models").resolve()
    assert info["actuators"] == 23

"""Where the models are, from a checkout and from an installed wheel.

The URDFs live in the top-level ``models/`` folder of the repository (a ROS-style package named
``coman_like``, with its own ``package.xml``).  The wheel ships the same folder as the package
``slopebal_drake.models``.  :func:`models_dir` finds whichever exists, and
:func:`configure_parser` registers it with a Drake ``Parser`` so that ``package://coman_like/...``
URLs resolve.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

PACKAGE_NAME = "coman_like"


def models_dir() -> Path:
    """Return the folder that holds ``package.xml`` and the URDFs.

    Raises:
        FileNotFoundError: if neither the checkout's ``models/`` nor the installed
            ``slopebal_drake.models`` package can be found.
    """
    spec = importlib.util.find_spec("slopebal_drake.models")
    candidates = []
    if spec is not None and spec.submodule_search_locations:
        candidates += [Path(p) for p in spec.submodule_search_locations]
    candidates.append(Path(__file__).resolve().parent.parent / "models")
    for folder in candidates:
        if (folder / "package.xml").is_file():
            return folder
    raise FileNotFoundError(
        "models folder not found: looked for package.xml in " + ", ".join(map(str, candidates))
    )


def model_url(filename: str) -> str:
    """``package://`` URL of a file in the models folder, e.g. ``model_url("coman_like.urdf")``."""
    return f"package://{PACKAGE_NAME}/{filename}"


def configure_parser(parser) -> None:
    """Register the ``coman_like`` package with a ``pydrake.multibody.parsing.Parser``."""
    package_map = parser.package_map()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.Add(PACKAGE_NAME, str(models_dir()))

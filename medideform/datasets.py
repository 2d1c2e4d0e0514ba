"""The bundled synthetic organs (``medideform.datasets_synthetic``: ``datasets_synthetic/``).

They are small, watertight, outward-oriented VTP surfaces in millimetres, made by
``datasets_synthetic/generate.py``; ``datasets_synthetic/README.md`` says what each is for and
its axes. They ship inside the installed package, so ``medideform datasets`` lists them and the
program's default demo (the heart) opens wherever medideform is installed.
"""

from __future__ import annotations

import os
from pathlib import Path

from medideform.errors import MeshLoadError
from medideform.resources import DATASETS_PACKAGE, bundled_dir

SYNTHETIC_ORGANS = ("heart", "stomach", "liver", "kidney")
#: The organ the demo opens.
DEFAULT_ORGAN = "heart"
#: Overrides where the synthetic meshes are looked for (e.g. an installed copy).
DATASETS_ENV = "MEDIDEFORM_DATASETS_DIR"


def synthetic_dir() -> Path:
    """Folder of the synthetic meshes: ``$MEDIDEFORM_DATASETS_DIR`` or the bundled one."""
    env = os.environ.get(DATASETS_ENV)
    if env:
        return Path(env).expanduser()
    return bundled_dir(DATASETS_PACKAGE)


def synthetic_mesh_path(name: str = DEFAULT_ORGAN) -> Path:
    """Path of a bundled synthetic organ mesh.

    Parameters
    ----------
    name : {"heart", "stomach", "liver", "kidney"}

    Raises
    ------
    MeshLoadError
        One line when the name is unknown or the file is missing.
    """
    key = str(name).strip().lower()
    if key not in SYNTHETIC_ORGANS:
        raise MeshLoadError(
            f"unknown synthetic organ {name!r}; choose one of {', '.join(SYNTHETIC_ORGANS)}"
        )
    path = synthetic_dir() / f"{key}.vtp"
    if not path.is_file():
        raise MeshLoadError(
            f"the synthetic {key} mesh is missing ({path}); "
            "regenerate it with: python -m medideform.datasets_synthetic.generate"
        )
    return path


def synthetic_meshes() -> dict[str, Path]:
    """Every bundled organ by name, in :data:`SYNTHETIC_ORGANS` order.

    Raises
    ------
    MeshLoadError
        One line when a mesh is missing (a broken installation).
    """
    return {name: synthetic_mesh_path(name) for name in SYNTHETIC_ORGANS}

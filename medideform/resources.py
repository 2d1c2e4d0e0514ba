"""Where the folders shipped with medideform are: the built-in motions and the synthetic organs.

The repository keeps them at its top (``plugins/``, ``datasets_synthetic/``); an installed
package carries them as ``medideform.builtin_plugins`` and ``medideform.datasets_synthetic``
(setup.py maps the folders). Both are found through :mod:`importlib.resources`, so they are
there wherever medideform is installed, from a wheel or editable.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import medideform

#: The built-in motions (the repository's ``plugins/``).
BUILTIN_PLUGINS_PACKAGE = "medideform.builtin_plugins"
#: The synthetic organs (the repository's ``datasets_synthetic/``).
DATASETS_PACKAGE = "medideform.datasets_synthetic"
#: The repository folder each package is built from (as in setup.py's ``BUNDLED``).
REPOSITORY_FOLDERS = {
    BUILTIN_PLUGINS_PACKAGE: "plugins",
    DATASETS_PACKAGE: "datasets_synthetic",
}


def bundled_dir(package: str) -> Path:
    """The folder of a bundled package (:data:`BUILTIN_PLUGINS_PACKAGE`, :data:`DATASETS_PACKAGE`).

    When ``medideform`` itself is imported from a source tree (``PYTHONPATH`` or an editable
    install), that tree's own folder is used: a checkout runs its own plugins and organs even
    where another checkout's editable install maps the package elsewhere. Otherwise the
    installed package's folder. A folder that cannot be found is returned as the path it
    would have in the source tree (callers check it exists).

    Parameters
    ----------
    package : str
        One of the keys of :data:`REPOSITORY_FOLDERS`.
    """
    root = Path(medideform.__file__).resolve().parent.parent
    source = root / REPOSITORY_FOLDERS[package]
    if (root / "pyproject.toml").is_file() and source.is_dir():
        return source
    try:
        return Path(str(importlib.resources.files(package)))
    except ModuleNotFoundError:
        return source

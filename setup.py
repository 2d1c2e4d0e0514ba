"""Packaging glue that setup.cfg cannot express: two repository folders shipped inside the package.

The repository keeps the built-in motions in ``plugins/`` and the synthetic organs in
``datasets_synthetic/`` at its top (the product's agreed layout). An installed medideform must
carry them too, so they are mapped under ``medideform`` as ``medideform.builtin_plugins`` and
``medideform.datasets_synthetic`` (``medideform.plugins`` is already the discovery module), never
installed as top-level packages called ``plugins``. Everything else is in setup.cfg;
:mod:`medideform.resources` finds the folders at run time.
"""

from __future__ import annotations

from setuptools import find_packages, setup

#: Package name -> the repository folder it is built from.
BUNDLED = {
    "medideform.builtin_plugins": "plugins",
    "medideform.datasets_synthetic": "datasets_synthetic",
}

setup(
    packages=find_packages(include=["medideform", "medideform.*"]) + list(BUNDLED),
    package_dir=BUNDLED,
)

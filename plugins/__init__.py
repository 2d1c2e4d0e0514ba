"""The built-in motions, installed as ``medideform.builtin_plugins`` (see setup.py).

Each module here is one plugin, found and imported by path by :mod:`medideform.plugins` like
any other plugin folder (names starting with ``_`` are skipped, so this file is not a plugin).
"""

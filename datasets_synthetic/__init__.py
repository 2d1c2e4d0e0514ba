"""The synthetic organs, installed as ``medideform.datasets_synthetic`` (see setup.py).

The meshes are package data; :mod:`medideform.datasets` lists and finds them, and
``python -m medideform.datasets_synthetic.generate`` (or ``generate.py`` here) remakes them.
"""

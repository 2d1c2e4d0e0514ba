"""``medideform batch``: one animation task per organ of a cohort, on a Dask cluster.

- :mod:`.cohort` turns INPUTs (files, globs, folders, CSV manifests) into checked case specs;
- :mod:`.case` runs one case on a worker through the code path of ``medideform animate``,
  in a staging folder renamed into place only when complete, with a per-case manifest;
- :mod:`.runner` starts (or connects to) the cluster, submits the cases, shows progress and
  collects what happened to each;
- :mod:`.report` writes ``summary.csv`` and ``summary.html``.
"""

from __future__ import annotations

"""Learning a motion from a measured 4D series, and transferring it to another organ.

Because the deformation is linear in the control positions (``X(t) = W @ V(t)``), the control
trajectory that best reproduces each measured frame is a small least-squares problem in the
free controls, with the hull fixed. :mod:`medideform.learn.fit` and
:mod:`medideform.learn.transfer` are numpy/scipy only (no Qt, no VTK);
:mod:`medideform.learn.series` reads the frames through :mod:`medideform.io`.
"""

from __future__ import annotations

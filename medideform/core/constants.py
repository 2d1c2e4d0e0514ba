"""Tolerances and defaults of the core, in one place."""

from __future__ import annotations

#: Newton stops when the reproduction error |W @ V - p| falls below this fraction of the
#: controls' extent (computed inside the solve as |sum beta_i q_i| / sum w_i).
RESIDUAL_TOL = 1e-12
#: A row is accepted only if |W @ V - p| is below this fraction of the controls' extent.
REPRODUCTION_TOL = 1e-11
#: A point closer than this fraction of the controls' extent to a control gets its unit row.
COINCIDENT_TOL = 1e-12
#: Iteration cap of the robust solve (cold start).
MAX_ITER = 200
#: Iteration cap of a warm-started attempt before falling back to the cold start.
WARM_MAX_ITER = 12
#: Consecutive (space-ordered) points per warm-started run; each run starts cold.
WARM_BLOCK = 256
#: Points per lane's warm-started run in the lanes kernel (LANES runs side by side per block).
LANE_RUN = 64
#: Newton steps a lane takes in lock-step before the scalar path finishes it.
LANE_MAX_STEPS = 8
#: When this few lanes of a group still iterate, the scalar path finishes them (a pass over
#: the controls costs the same for one lane as for all).
LANE_MIN_ACTIVE = 4
#: Backtracking halvings per Newton step.
MAX_BACKTRACK = 40
#: Points per chunk: bounds memory and sets the progress/cancel granularity.
CHUNK_SIZE = 32768
#: Default enlargement of the bounding box for the eight hull points (fraction of each side).
HULL_MARGIN = 0.2
#: Relative tolerance of the inside-hull test (fraction of the controls' extent).
HULL_TOL = 1e-12

# --- limits on plugin code (medideform.core.timelimit) ---------------------------------------
#: Seconds one call of a motion plugin (positions, period, check_params) may run.
MOTION_TIME_LIMIT_S = 5.0
#: Seconds a plugin's suggest_controls may run (it sees the whole mesh).
SUGGEST_TIME_LIMIT_S = 60.0
#: Environment variable overriding both limits (seconds; tests use a short one).
MOTION_TIME_LIMIT_ENV = "MEDIDEFORM_MOTION_TIMEOUT_S"

"""Names, limits and defaults of ``medideform batch`` (one place, so docs and tests agree)."""

from __future__ import annotations

from medideform.formats import SERIES_FORMATS

#: Folder (inside the output folder) where cases are written before they are renamed into place.
STAGING_DIR = ".staging"
#: Lock file held while a batch writes into an output folder (two runs would clobber each other).
LOCK_FILE = ".batch.lock"
#: The per-case manifest, written last: its presence (and its hashes) is what "complete" means.
CASE_MANIFEST = "case.json"
#: ``format`` field of a case manifest, and its version.
CASE_FORMAT = "medideform-batch-case"
CASE_FORMAT_VERSION = 1
#: The captured output of ``animate`` for one case (warnings, its own summary lines).
CASE_LOG = "log.txt"
#: Sub-folder of a case holding its frame series.
FRAMES_DIR = "frames"
#: Per-frame metrics CSV of a case (with --metrics).
METRICS_FILE = "metrics.csv"
SUMMARY_CSV = "summary.csv"
SUMMARY_HTML = "summary.html"

#: Frame series formats; "none" writes no frames (video and metrics only).
FORMATS = (*SERIES_FORMATS, "none")
#: Hex digits of the hash that tells apart cases whose file stems clash.
CLASH_HASH_DIGITS = 8

#: Topic of the events workers send (case started, per-case progress).
EVENT_TOPIC = "medideform-batch"
#: A worker sends per-case progress at most this often (seconds).
EVENT_INTERVAL_S = 0.5
#: Times a case is tried again after the worker running it died (then it is recorded as failed).
ALLOWED_WORKER_DEATHS = 2
#: Seconds to wait for the first worker of an existing cluster (``--scheduler``).
SCHEDULER_WAIT_S = 60.0
#: Dashboard address of a local cluster (another free port is taken when it is busy).
LOCAL_DASHBOARD = ":8787"
#: Thread-count variables set to 1 in every local worker (one thread per process, so N
#: workers use N cores and the BLAS/OpenMP/numba pools do not oversubscribe them).
THREAD_ENV = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMBA_NUM_THREADS",
)

#: Stages timed per case (the engine's, see ``medideform.animation.STAGES``) + the total.
STAGE_COLUMNS = (
    "load",
    "weights",
    "setup",
    "deformation",
    "metrics",
    "rendering",
    "encoding",
    "export",
)
#: Columns of summary.csv, in order.
SUMMARY_COLUMNS = (
    "case",
    "input",
    "status",
    "reason",
    "attempts",
    "motion",
    "vertices",
    "unit",
    "frames",
    "volume_min_ml",
    "volume_max_ml",
    "ef_produced_pct",
    "ef_requested_pct",
    *(f"{s}_s" for s in STAGE_COLUMNS),
    "total_s",
    "worker_peak_rss_mb",
    "worker",
)

"""A disk cache of weight matrices, keyed by the mesh's SHA-256 and the exact control points.

Reopening a session must not recompute the weights, but a cached matrix is never trusted: its
``.npy`` header is checked against the expected shape and the file size before any data is
read, it is loaded with ``allow_pickle=False`` (so no file can run code), and its rows are
checked (finite, non-negative, summing to one; optionally reproducing the mesh). Rows that
pass all of that can still be wrong (any convex combination reproducing a point does), so
when the points are given a few rows chosen at random are solved again and compared: a
matrix tampered in a fraction f of its rows escapes with probability (1 - f) ** RESOLVE_ROWS
(a wholly crafted one never). A file that fails any check is deleted and the caller recomputes.

The cache owns only what it wrote: a manifest (``MANIFEST_NAME``) in the folder names its
files, and clearing or the size limit removes nothing else, so a cache folder shared with
the user's own files (``--cache-dir ~/data``) never loses one of them.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import re
import secrets
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core.constants import COINCIDENT_TOL
from medideform.io.atomic import atomic_path

log = logging.getLogger(__name__)

#: Environment variable naming the cache folder (wins over XDG_CACHE_HOME).
CACHE_ENV = "MEDIDEFORM_CACHE_DIR"
#: Default size limit; the least recently used matrices are dropped beyond it.
DEFAULT_MAX_BYTES = 4 * 1024**3
#: |row sum - 1| allowed, per stored dtype (float32 rows carry ~n * 6e-8 rounding).
ROW_SUM_TOL = {np.dtype(np.float64): 1e-9, np.dtype(np.float32): 1e-5}
#: |W @ controls - points| allowed, as a fraction of the controls' extent, per dtype.
REPRODUCTION_TOL = {np.dtype(np.float64): 1e-9, np.dtype(np.float32): 1e-5}
_SUFFIX = ".npy"
#: The manifest naming the files this cache wrote (and the lock file guarding it).
MANIFEST_NAME = ".medideform-weights-cache.json"
LOCK_NAME = ".medideform-weights-cache.lock"
MANIFEST_FORMAT = "medideform-weights-cache"
#: Rows re-solved on every load that has the points (all of them for smaller meshes; see
#: the module's docstring and :func:`_check_resolved`).
RESOLVE_ROWS = 4096
#: Relative residual of a re-solved row allowed, per stored dtype (measured: 1e-15 for
#: float64 rows, 4e-8 for float32; a row off by delta leaves about 2 delta).
RESOLVE_TOL = {np.dtype(np.float64): 1e-9, np.dtype(np.float32): 1e-5}
#: Schemes whose rows can be re-solved from (points, controls) alone.
_RESOLVABLE = ("s",)
_ENTRY_RE = re.compile(r"[A-Za-z0-9]{1,16}-[0-9a-f]{48}\.npy")


def default_cache_dir() -> Path:
    """``$MEDIDEFORM_CACHE_DIR``, else ``$XDG_CACHE_HOME/medideform/weights``, else
    ``~/.cache/medideform/weights``."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg and os.path.isabs(xdg) else Path.home() / ".cache"
    return base / "medideform" / "weights"


def _controls_array(controls: ArrayLike) -> NDArray[np.float64]:
    c = np.ascontiguousarray(controls, dtype="<f8")
    if c.ndim != 2 or c.shape[1] != 3:
        raise ValueError(f"controls must be an (n, 3) array, got shape {c.shape}")
    return c


class WeightsCache:
    """Weight matrices on disk, one ``.npy`` per (mesh, controls, scheme).

    Parameters
    ----------
    directory : path-like, optional
        Defaults to :func:`default_cache_dir`.
    max_bytes : int
        Total size kept; older entries (by last use) are removed after a ``put``.
    """

    def __init__(
        self, directory: str | os.PathLike | None = None, max_bytes: int = DEFAULT_MAX_BYTES
    ) -> None:
        self.directory = Path(directory) if directory is not None else default_cache_dir()
        self.max_bytes = int(max_bytes)

    def key(self, mesh_sha256: str, controls: ArrayLike, n_points: int, scheme: str = "s") -> str:
        """Cache key: a hash of the scheme, mesh hash, vertex count and the controls' bytes.

        Controls are compared bit for bit: a control point moved by any amount is another key.
        """
        c = _controls_array(controls)
        h = hashlib.sha256()
        h.update(
            f"medideform-weights|{scheme}|{mesh_sha256.lower()}|{int(n_points)}|"
            f"{c.shape[0]}|".encode()
        )
        h.update(c.tobytes())
        return f"{_safe(scheme)}-{h.hexdigest()[:48]}"

    def path(self, key: str) -> Path:
        return self.directory / f"{key}{_SUFFIX}"

    def get(
        self,
        mesh_sha256: str,
        controls: ArrayLike,
        n_points: int,
        scheme: str = "s",
        *,
        points: ArrayLike | None = None,
    ) -> NDArray | None:
        """The cached (n_points, n) matrix, or None when absent, stale or damaged.

        Parameters
        ----------
        points : (n_points, 3) float, optional
            When given, the matrix must also reproduce them (``W @ controls == points``).
        """
        c = _controls_array(controls)
        target = self.path(self.key(mesh_sha256, c, n_points, scheme))
        if not target.is_file():
            return None
        if target.name not in self._owned():
            return None  # not written by this cache: neither trusted nor removed
        try:
            W = _load_checked(target, (int(n_points), len(c)))
            _check_rows(W)
            if points is not None:
                pts = np.asarray(points, dtype=np.float64)
                _check_reproduction(W, c, pts)
                if scheme in _RESOLVABLE:
                    _check_resolved(W, c, pts)
        except (ValueError, OSError, EOFError) as exc:
            log.warning("dropping damaged weights cache %s: %s", target.name, exc)
            self._remove(target)
            return None
        try:  # mark as recently used for the size limit
            os.utime(target)
        except OSError:
            pass
        return W

    def put(self, mesh_sha256: str, controls: ArrayLike, W: ArrayLike, scheme: str = "s") -> None:
        """Store ``W`` (n_points, n) atomically. A cache that cannot be written is only logged:
        the weights are still in memory and the program carries on."""
        c = _controls_array(controls)
        W = np.asarray(W)
        if W.dtype not in ROW_SUM_TOL:
            raise ValueError(f"weights must be float64 or float32, got {W.dtype}")
        if W.ndim != 2 or W.shape[1] != len(c):
            raise ValueError(f"weights of shape {W.shape} do not match {len(c)} controls")
        _check_rows(W)
        target = self.path(self.key(mesh_sha256, c, W.shape[0], scheme))
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            with self._locked():
                # Listed first: a crash between the two leaves a name without a file (harmless),
                # never a file of ours the manifest does not name.
                self._write_manifest(self._owned() | {target.name})
                with atomic_path(target) as tmp:
                    with open(tmp, "wb") as fh:
                        np.save(fh, np.ascontiguousarray(W), allow_pickle=False)
        except OSError as exc:
            log.warning("weights cache not written (%s): %s", target, exc)
            return
        self._prune(keep=target)

    def clear(self) -> None:
        """Remove every matrix this cache wrote (nothing else in the folder)."""
        for p in self._entries():
            self._remove(p)

    # ---------------------------------------------------------------------------- manifest
    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        """Serialise manifest updates between processes sharing the folder (POSIX)."""
        try:
            import fcntl
        except ImportError:  # Windows: last writer wins; at worst a file is left unnamed
            yield
            return
        with open(self.directory / LOCK_NAME, "a+b") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def _owned(self) -> set[str]:
        """Names of the files this cache wrote (from its manifest; empty if none or unreadable)."""
        try:
            doc = json.loads((self.directory / MANIFEST_NAME).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return set()
        if not isinstance(doc, dict) or doc.get("format") != MANIFEST_FORMAT:
            return set()
        files = doc.get("files")
        if not isinstance(files, list):
            return set()
        return {f for f in files if isinstance(f, str) and _ENTRY_RE.fullmatch(f)}

    def _write_manifest(self, names: set[str]) -> None:
        from medideform.io.atomic import write_text_atomic

        doc = {
            "format": MANIFEST_FORMAT,
            "version": 1,
            "note": "files written by medideform's weights cache; only these are removed",
            "files": sorted(names),
        }
        write_text_atomic(self.directory / MANIFEST_NAME, json.dumps(doc, indent=1) + "\n")

    def _remove(self, p: Path) -> None:
        """Remove one of our files and its manifest entry."""
        try:
            with self._locked():
                owned = self._owned()
                if p.name not in owned:
                    return
                _unlink(p)
                self._write_manifest(owned - {p.name})
        except OSError as exc:
            log.warning("weights cache entry %s not removed: %s", p.name, exc)

    def _entries(self) -> list[Path]:
        owned = self._owned()
        try:
            return [
                p
                for p in self.directory.iterdir()
                if p.name in owned and p.is_file() and not p.is_symlink()
            ]
        except OSError:
            return []

    def _prune(self, keep: Path) -> None:
        entries = []
        for p in self._entries():
            try:
                st = p.stat()
            except OSError:
                continue
            entries.append((st.st_mtime, st.st_size, p))
        total = sum(e[1] for e in entries)
        for _, size, p in sorted(entries, key=lambda e: e[0]):
            if total <= self.max_bytes:
                break
            if p != keep:
                self._remove(p)
                total -= size


def _safe(scheme: str) -> str:
    return "".join(ch for ch in str(scheme) if ch.isalnum())[:16] or "w"


def _unlink(p: Path) -> None:
    try:
        p.unlink()
    except OSError:
        pass


def _load_checked(path: Path, shape: tuple[int, int]) -> NDArray:
    """Load a ``.npy`` only after its header matches ``shape`` and the file size."""
    with open(path, "rb") as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            hshape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version in ((2, 0), (3, 0)):
            hshape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise ValueError(f"unsupported .npy version {version}")
        if dtype not in ROW_SUM_TOL:
            raise ValueError(f"dtype {dtype} is not a float weight matrix")
        if tuple(hshape) != shape:
            raise ValueError(f"shape {tuple(hshape)} but {shape} expected")
        expected = fh.tell() + int(np.prod(shape)) * dtype.itemsize
    if path.stat().st_size != expected:
        raise ValueError(f"file is {path.stat().st_size} bytes, {expected} expected")
    W = np.load(path, allow_pickle=False)
    if W.shape != shape:
        raise ValueError(f"loaded shape {W.shape}")
    return W


def _check_rows(W: NDArray) -> None:
    if not np.isfinite(W).all():
        raise ValueError("non-finite weights")
    if W.size and W.min() < 0:
        raise ValueError("negative weights")
    sums = W.sum(axis=1, dtype=np.float64)
    if W.shape[0] and np.abs(sums - 1.0).max() > ROW_SUM_TOL[W.dtype]:
        raise ValueError("rows do not sum to one")


def _check_reproduction(W: NDArray, controls: NDArray, points: NDArray) -> None:
    if points.shape != (W.shape[0], 3):
        raise ValueError(f"points of shape {points.shape} for {W.shape[0]} rows")
    extent = float(np.linalg.norm(controls.max(axis=0) - controls.min(axis=0))) or 1.0
    err = np.abs(np.asarray(W, dtype=np.float64) @ controls - points).max(initial=0.0)
    if err > REPRODUCTION_TOL[W.dtype] * extent:
        raise ValueError(f"weights do not reproduce the mesh (error {err:.3g} mm)")


def _check_resolved(W: NDArray, controls: NDArray, points: NDArray) -> None:
    """Re-solve ``RESOLVE_ROWS`` rows picked at random (unpredictably: a crafted file cannot
    know which) and compare them with the cached ones.

    An S-Celestial row is ``w_i = t_i^2 / d_i`` (normalised), where ``d_i = |v_i - p|``,
    ``q_i = (v_i - p) / d_i`` and ``t_i`` is the positive root of
    ``t^2 - 2 t (q_i . z) - rho = 0`` for one ``z`` in the unit ball and ``rho = 1 - |z|^2 > 0``
    (paper section 5; ``medideform.core._kernels``); the root is unique and ``W @ controls = p``
    is checked separately. So with ``u_i = sqrt(w_i d_i)`` (proportional to ``t_i``) the
    row's solution ``x = z / a, r = rho / a^2`` satisfies the linear equations
    ``2 u_i q_i . x + r = u_i^2`` exactly: it is re-solved here in closed form, by least
    squares over the n controls (numpy only, no solver start-up), and the row is accepted only
    when every equation holds to ``RESOLVE_TOL`` (relative) with ``r > 0``. A row moved by
    ``delta`` from the true one leaves a residual of about ``2 delta``.
    """
    n_rows, n = W.shape
    if n_rows == 0:
        return
    rng = np.random.default_rng(secrets.randbits(64))
    rows = np.sort(rng.choice(n_rows, size=min(RESOLVE_ROWS, n_rows), replace=False))
    w = np.asarray(W[rows], dtype=np.float64)
    D = controls[None, :, :] - points[rows][:, None, :]
    d = np.sqrt(np.einsum("kni,kni->kn", D, D))
    extent = float(np.linalg.norm(controls.max(axis=0) - controls.min(axis=0))) or 1.0
    on_control = d.min(axis=1) <= COINCIDENT_TOL * extent
    if on_control.any():  # a point on a control has that control's unit row
        k = d[on_control].argmin(axis=1)
        unit = np.zeros((int(on_control.sum()), n))
        unit[np.arange(len(k)), k] = 1.0
        if np.abs(w[on_control] - unit).max() > RESOLVE_TOL[W.dtype]:
            raise ValueError("a point on a control point does not have its unit row")
        w, D, d = w[~on_control], D[~on_control], d[~on_control]
        if len(w) == 0:
            return
    u = np.sqrt(w * d)
    A = np.empty((len(w), n, 4))
    A[:, :, :3] = (2.0 * u / d)[:, :, None] * D
    A[:, :, 3] = 1.0
    b = u * u
    M = np.einsum("kni,knj->kij", A, A)
    with np.errstate(all="ignore"):
        try:
            x = np.linalg.solve(M, np.einsum("kni,kn->ki", A, b)[:, :, None])[:, :, 0]
            # One step of refinement: the normal equations square the condition number.
            res = b - np.einsum("kni,ki->kn", A, x)
            x += np.linalg.solve(M, np.einsum("kni,kn->ki", A, res)[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            raise ValueError("rows are not S-Celestial rows (degenerate)") from None
        err = np.abs(np.einsum("kni,ki->kn", A, x) - b).max(axis=1) / b.max(axis=1)
    worst = float(np.nanmax(err, initial=0.0)) if np.isfinite(err).all() else np.inf
    if worst > RESOLVE_TOL[W.dtype] or not (x[:, 3] > 0).all():
        raise ValueError(
            f"re-solved rows differ from the cached ones (relative residual {worst:.3g})"
        )

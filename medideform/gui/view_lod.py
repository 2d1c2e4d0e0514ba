"""Level of detail of the view: a proxy on a subset of the mesh's vertices while the motion
plays or the user drags (camera or handle), the full mesh when paused, for screenshots and when
a recording runs (the video is drawn at full detail).

The proxy's vertices are rows of the mesh, so it is deformed by the same weights' rows
(``W[rows] @ controls``) and moves exactly like the mesh there.

Under software GL a frame of the proxy, or of any mesh of up to some 20k vertices, is bound by
pixels, not vertices (every fragment is shaded on the CPU), so while the motion plays, and no
mouse button is held in the view, the scene is rendered at :data:`LOD_RENDER_SCALE` of the
view's side and the widget's blit scales it up (as ParaView's image reduction does); text keeps
its size (the render's DPI follows). VTK reads mouse events in the view's full pixels: a press,
a wheel step or a key restores the full resolution before VTK sees it.
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from PyQt5 import QtCore

from medideform.render.lod import vertex_subset_proxy
from medideform.render.organ_scene import OrganScene

if TYPE_CHECKING:
    from medideform.session import Session

log = logging.getLogger("medideform.gui")

#: Meshes with more vertices than this get a level-of-detail proxy while playing or dragging:
#: under software GL a 100k-vertex frame costs ~100 ms to draw, a proxy of a few thousand ~15.
LOD_MIN_VERTICES = 20_000
#: Vertices of the proxy (a subset of the mesh's: its rows of W deform it exactly).
LOD_TARGET_VERTICES = 6_000
#: The render window asks for more than this many frames per second while the user drags the
#: camera or a handle (VTK's interactor "desired update rate"; at rest it asks for ~0.0001).
INTERACTIVE_RATE = 1.0
#: While the motion plays under software GL, the scene renders at this fraction of the view's
#: width and height (a quarter of the pixels at 0.5; 1.0: off). Measured at 946x739 under
#: llvmpipe: the rasterizer's CPU per frame drops from ~50 ms to ~31 ms for the 100k mesh's
#: proxy, from ~45 to ~35 for the 11.6k heart (the blit and Qt's composition stay full size).
LOD_RENDER_SCALE = 0.5


class LevelOfDetail:
    """Which of the organ's two meshes is drawn, and keeping the full one current.

    Parameters
    ----------
    session : medideform.session.Session
        Deforms the vertices (all, or the proxy's rows).
    scene : OrganScene
        Draws them.
    render_window : vtkRenderWindow
        Its desired update rate tells a user's drag; every render first asks :meth:`choose`.
    dragging : callable
        A handle drag is in progress.
    render : callable
        Renders the view now (after catching up to full detail).
    """

    def __init__(
        self,
        session: Session,
        scene: OrganScene,
        render_window: Any,
        dragging: Callable[[], bool],
        render: Callable[[], None],
        interactor: Any = None,
        software_gl: Callable[[], bool] = lambda: True,
    ) -> None:
        self.session = session
        self.scene = scene
        self._ren_win = render_window
        self._dragging = dragging
        self._render = render
        self.enabled = True  # False: always full detail and resolution (the bench compares)
        self.min_vertices = LOD_MIN_VERTICES
        self.target_vertices = LOD_TARGET_VERTICES
        self.live = False  # set by the window while the motion plays
        self.stale: NDArray[np.float64] | None = None  # controls the full mesh lags behind
        self._pending = False
        self._interactor = interactor
        self._software_gl = software_gl
        self.render_scale = LOD_RENDER_SCALE
        self.held = False  # a mouse button is down in the view: full resolution
        self._full_dpi = 0
        #: CPU seconds spent per stage (deform, normals, render) and renders: the benchmark
        #: reads them to split a frame's time.
        self.cpu: defaultdict[str, float] = defaultdict(float)
        render_window.AddObserver("StartEvent", self.choose)

    def build(self, points: NDArray[np.float64], faces: NDArray[np.int64]) -> None:
        """The proxy topology, once per mesh: vertex-subset clustering of the rest shape."""
        self.stale = None
        self.scene.set_proxy(None, None)
        if len(points) <= self.min_vertices:
            return
        rows, tri = vertex_subset_proxy(points, faces, self.target_vertices)
        if len(rows) == 0 or len(rows) >= len(points) or not len(tri):
            return
        self.scene.set_proxy(rows, tri)
        log.info(
            "level-of-detail proxy: %d of %d vertices, %d triangles",
            len(rows),
            len(points),
            len(tri),
        )

    @property
    def full_current(self) -> bool:
        return self.stale is None

    def show_deformed(
        self, controls: NDArray[np.float64], live: bool
    ) -> NDArray[np.float64] | None:
        """Deform by ``controls``: live with a proxy only its rows (returns None), else the full
        mesh (returns its (N, 3) points)."""
        s, rows = self.session, self.scene.proxy_rows
        t0 = time.perf_counter()
        if live and self.enabled and rows is not None:
            pts = s.deformed_points(controls, rows=rows)
            t1 = time.perf_counter()
            self.scene.show_proxy_points(pts)
            self.stale = np.array(controls, dtype=np.float64)
            self._count(t0, t1)
            return None
        pts = s.deformed_points(controls)
        t1 = time.perf_counter()
        self.show_points(pts)
        self._count(t0, t1)
        return pts

    def _count(self, t0: float, t1: float) -> None:
        self.cpu["deform"] += t1 - t0
        self.cpu["normals"] += time.perf_counter() - t1

    def show_points(self, points: NDArray[np.float64]) -> None:
        """The full mesh (and its proxy) at ``points`` (N, 3): the full mesh is current."""
        if self.scene.mesh.n_points != len(points):
            return
        self.scene.show_points(points)
        self.stale = None

    def full_detail(self) -> None:
        """Draw the full mesh now, deforming it first if only the proxy followed the motion."""
        self._pending = False
        if self.stale is not None and self.session.weights_ready:
            controls, self.stale = self.stale, None
            try:
                self.show_points(self.session.deformed_points(controls))
            except ValueError:  # the controls changed count meanwhile: the next frame redraws
                pass
        self.stale = None
        self._render()

    def set_live(self, on: bool) -> None:
        """The motion plays (proxy) or stops (full detail at once)."""
        self.live = bool(on)
        if not self.live:
            self.full_detail()

    def catch_up(self) -> None:
        """After a drag drawn with the proxy: full detail once the events in hand are done."""
        if self.stale is not None and not self.live and not self._pending:
            self._pending = True
            QtCore.QTimer.singleShot(0, self.full_detail)

    @property
    def reduced(self) -> bool:
        """The render window is smaller than the view (reduced resolution while playing)."""
        if self._interactor is None:
            return False
        return tuple(self._ren_win.GetSize()) != tuple(self._interactor.GetSize())

    def set_resolution(self, reduced: bool) -> None:
        """Render at :attr:`render_scale` of the view's side (``reduced``) or at its full size;
        text keeps its size on screen (the DPI scales with the pixels)."""
        if self._interactor is None:
            return
        rw = self._ren_win
        full = tuple(int(v) for v in self._interactor.GetSize())
        if min(full) <= 1:  # not realized yet
            return
        size = tuple(rw.GetSize())
        if size == full:  # the widget sets the DPI with the size (resizes included)
            self._full_dpi = int(rw.GetDPI())
        f = self.render_scale
        want = tuple(max(1, round(v * f)) for v in full) if reduced else full
        if size != want and self._full_dpi:
            rw.SetSize(*want)
            rw.SetDPI(max(1, round(self._full_dpi * f)) if reduced else self._full_dpi)

    def choose(self, *_args: Any) -> None:
        """Before each render: the proxy while live, dragging, or while the full mesh lags; the
        reduced resolution while live and nothing is held in the view."""
        self.set_resolution(
            self.live
            and self.enabled
            and not self.held
            and self.render_scale < 1.0
            and self._software_gl()
        )
        if self.scene.proxy_rows is None:
            return
        if not self.enabled:
            self.scene.use_proxy(False)
            return
        interacting = self._ren_win.GetDesiredUpdateRate() > INTERACTIVE_RATE
        self.scene.use_proxy(self.live or interacting or self.stale is not None)
        if not (self.live or interacting or self._dragging()):
            self.catch_up()  # a drag just ended: after this render, not inside it


class HoldWatch(QtCore.QObject):
    """Tells ``lod`` while a mouse button is down in ``widget``: VTK reads a press in the view's
    full pixels, so the full resolution is restored before the widget handles it (and for a
    wheel step or a key, which VTK also reads at the pointer, until the next frame).

    Parameters
    ----------
    widget : QWidget
        The 3D view's interactor widget.
    lod : LevelOfDetail
    """

    def __init__(self, widget: QtCore.QObject, lod: LevelOfDetail) -> None:
        super().__init__(widget)
        self.widget = widget
        self.lod = lod
        widget.installEventFilter(self)

    def eventFilter(self, obj: QtCore.QObject, ev: QtCore.QEvent) -> bool:  # noqa: N802 - Qt API
        kind = ev.type()
        if obj is self.widget:
            if kind in (QtCore.QEvent.MouseButtonPress, QtCore.QEvent.MouseButtonDblClick):
                self.lod.held = True
                self.lod.set_resolution(False)
            elif kind in (QtCore.QEvent.Wheel, QtCore.QEvent.KeyPress):
                self.lod.set_resolution(False)
            elif kind == QtCore.QEvent.MouseButtonRelease and not ev.buttons():
                self.lod.held = False
        return False

    def close(self) -> None:
        self.widget.removeEventFilter(self)

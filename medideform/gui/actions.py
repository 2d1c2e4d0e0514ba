"""The window's actions, menus and toolbar (and which of them a state enables).

Every action is added to the window too, so its shortcut works with the menus closed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from PyQt5 import QtGui, QtWidgets

from medideform.gui.viewport import CAMERA_PRESETS

if TYPE_CHECKING:
    from medideform.gui.app import MainWindow

#: The placement modes: name, button text, shortcut, tip.
MODES = (
    ("select", "Select", "S", "Click a point to select; drag its handle to move it"),
    ("surface", "Surface", "A", "Click the organ to place a point, offset along the normal"),
    ("viewline", "View line", "L", "Click: view ray becomes a line; rotate; click the line"),
    ("deform", "Deform", "D", "Drag a point: the organ follows live"),
)
#: Range of the surface placement's offset along the normal, in mm.
OFFSET_RANGE_MM = (-1000.0, 1000.0)
HELP_TEXT = (
    "Open a mesh (Ctrl+O or drop a file). The 8 grey cubes are hull points.\n"
    "Place points: On surface (A), View line (L) or type them in the table.\n"
    "Drag the selected point's blue handle; Esc cancels, Ctrl+Z undoes.\n"
    "Choose a motion, press Space to play, Ctrl+R to record a video."
)


class WindowActions:
    """Builds the window's actions, its menu bar and its toolbar from the window's parts.

    Parameters
    ----------
    win : MainWindow
        The window: its parts (files, exports, learn, autosaver, edit, weights, status,
        viewport, timeline, docks) are connected to the actions; the actions, menus and
        toolbar are added to it.
    """

    def __init__(self, win: MainWindow) -> None:
        self.win = win
        st = win.style()
        A = self._action
        files, exports, edit, vp = win.files, win.exports, win.edit, win.viewport
        self.open = A(
            "&Open mesh or session…",
            files.open_dialog,
            QtGui.QKeySequence.Open,
            "Open a surface mesh (STL, VTP, VTK, OBJ, PLY, OFF) or a .mdf.json session",
        )
        self.open.setIcon(st.standardIcon(QtWidgets.QStyle.SP_DialogOpenButton))
        self.save = A(
            "&Save session",
            files.save,
            QtGui.QKeySequence.Save,
            "Save mesh reference, controls, motion and camera (.mdf.json)",
        )
        self.save.setIcon(st.standardIcon(QtWidgets.QStyle.SP_DialogSaveButton))
        self.save_as = A("Save session &as…", files.save_as, "Ctrl+Shift+S")
        self.import_controls = A("&Import control points…", files.import_controls_dialog)
        self.export_controls = A("E&xport control points…", files.export_controls_dialog)
        self.export_frame = A(
            "Export current &frame…",
            exports.export_frame_dialog,
            "Ctrl+E",
            "Write the mesh as shown (deformed) to STL/VTP/PLY/OBJ",
        )
        self.export_series = A(
            "Export frame &series…",
            exports.export_series_dialog,
            "Ctrl+Shift+E",
            "One mesh per frame (+ .pvd for ParaView)",
        )
        self.export_animation = A(
            "Export &animation (glTF, web page)…",
            exports.export_animation_dialog,
            None,
            "The motion as one .glb with morph targets (Blender, PowerPoint, AR) or one "
            "self-contained .html page that plays offline",
        )
        self.record = A(
            "&Record video…",
            exports.show_record_dialog,
            "Ctrl+R",
            "Record the motion as MP4 or GIF",
        )
        self.record.setIcon(st.standardIcon(QtWidgets.QStyle.SP_DialogYesButton))
        self.learn = A(
            "&Learn motion from series…",
            win.learn.learn_motion_dialog,
            None,
            "Fit a motion to a measured series of meshes (one cycle of cine MRI "
            "or 4D CT surfaces) and play it on frame 0",
        )
        self.restore = A("Restore &autosave", win.autosaver.restore_autosave)
        self.quit = A("&Quit", win.close, QtGui.QKeySequence.Quit)
        self.undo = A("&Undo", edit.undo, "Ctrl+Z", "Undo the last edit")
        self.undo.setIcon(st.standardIcon(QtWidgets.QStyle.SP_ArrowBack))
        self.redo = A("&Redo", edit.redo, ["Ctrl+Shift+Z", "Ctrl+Y"], "Redo")
        self.redo.setIcon(st.standardIcon(QtWidgets.QStyle.SP_ArrowForward))
        self.escape = A("Cancel drag / drop view line", edit.escape, "Esc")
        self.delete = A(
            "&Delete point",
            win.views.points_dock.delete_selected,
            None,
            "Remove the selected free control point",
        )
        self.reset = A(
            "Reset to hull points",
            edit.reset_controls,
            None,
            "Remove all free points; put the hull points back (undoable)",
        )
        self.compute = A("&Compute weights now", win.weights.start_now, "F5")
        self.cancel = A("Cancel computation", win.status.cancel)
        self.play = A("&Play / pause", win.timeline.toggle, "Space")

        self.mode_group = QtWidgets.QActionGroup(win)
        self.modes: dict[str, QtWidgets.QAction] = {}
        for mode, text, key, tip in MODES:
            a = A(text, lambda _c=False, m=mode: edit.set_mode(m), key, tip, checkable=True)
            self.mode_group.addAction(a)
            self.modes[mode] = a
        self.modes["select"].setChecked(True)
        edit.modeChanged.connect(lambda m: self.modes[m].setChecked(True))

        self.hull = A(
            "Hull", vp.set_show_hull, "H", "Show the 8 hull points and their box", checkable=True
        )
        self.hull.setChecked(True)
        self.heat = A(
            "Heat map",
            vp.set_heatmap,
            None,
            "Colour the organ by its displacement from rest (mm)",
            checkable=True,
        )
        self.ghost = A(
            "Ghost",
            vp.set_ghost,
            None,
            "Show the rest shape as a translucent surface",
            checkable=True,
        )
        self.cameras: dict[str, QtWidgets.QAction] = {}
        for k, name in enumerate(CAMERA_PRESETS, start=1):
            self.cameras[name] = A(
                name.capitalize(),
                lambda _c=False, n=name: vp.camera_preset(n),
                f"Ctrl+{k}",
                f"Look at the organ from {name}",
            )
        self.help = A("Quick help", self.show_help, QtGui.QKeySequence.HelpContents)
        self._build_menus()
        self._build_toolbar()

    def _action(
        self,
        text: str,
        slot: Callable[..., object],
        shortcut: object = None,
        tip: str = "",
        checkable: bool = False,
    ) -> QtWidgets.QAction:
        a = QtWidgets.QAction(text, self.win)
        if shortcut is not None:
            if isinstance(shortcut, (list, tuple)):
                a.setShortcuts([QtGui.QKeySequence(s) for s in shortcut])
            else:
                a.setShortcut(QtGui.QKeySequence(shortcut))
        if tip:
            a.setStatusTip(tip)
            a.setToolTip(tip)
        a.setCheckable(checkable)
        a.triggered.connect(slot)
        self.win.addAction(a)
        return a

    def _build_menus(self) -> None:
        win = self.win
        mb = win.menuBar()
        m = mb.addMenu("&File")
        for a in (
            self.open,
            win.files.recent.menu,
            self.save,
            self.save_as,
            None,
            self.import_controls,
            self.export_controls,
            None,
            self.export_frame,
            self.export_series,
            self.export_animation,
            self.record,
            self.learn,
            None,
            self.restore,
            self.quit,
        ):
            if a is None:
                m.addSeparator()
            elif isinstance(a, QtWidgets.QMenu):
                m.addMenu(a)
            else:
                m.addAction(a)
        m = mb.addMenu("&Edit")
        for a in (self.undo, self.redo, self.escape, self.delete, self.reset):
            m.addAction(a)
        m.addSeparator()
        for a in self.modes.values():
            m.addAction(a)
        m = mb.addMenu("&View")
        for a in (self.hull, self.heat, self.ghost):
            m.addAction(a)
        cm = m.addMenu("&Camera")
        for a in self.cameras.values():
            cm.addAction(a)
        m.addSeparator()
        for d in win.views.docks:
            m.addAction(d.toggleViewAction())
        m = mb.addMenu("&Animation")
        for a in (self.play, self.compute, self.cancel, self.record):
            m.addAction(a)
        mb.addMenu("&Help").addAction(self.help)

    def _build_toolbar(self) -> None:
        win, vp = self.win, self.win.viewport
        tb = win.addToolBar("Main")
        tb.setObjectName("MainToolbar")
        for a in (self.open, self.save, None, self.undo, self.redo, None):
            tb.addSeparator() if a is None else tb.addAction(a)
        tb.addWidget(QtWidgets.QLabel(" Place: "))
        for a in self.modes.values():
            tb.addAction(a)
        tb.addWidget(QtWidgets.QLabel(" offset "))
        self.offset_box = QtWidgets.QDoubleSpinBox(win)
        self.offset_box.setRange(*OFFSET_RANGE_MM)
        self.offset_box.setDecimals(1)
        self.offset_box.setSuffix(" mm")
        self.offset_box.setToolTip(
            "Surface placement: distance along the outward normal (negative = inside the organ)"
        )
        self.offset_box.valueChanged.connect(lambda v: setattr(vp, "surface_offset", v))
        tb.addWidget(self.offset_box)
        tb.addSeparator()
        for a in (self.hull, self.heat, self.ghost):
            tb.addAction(a)
        self.camera_box = QtWidgets.QComboBox(win)
        self.camera_box.addItems([n.capitalize() for n in CAMERA_PRESETS])
        self.camera_box.setToolTip("Camera preset (LPS: left = +x, posterior = +y, superior = +z)")
        self.camera_box.activated.connect(lambda i: vp.camera_preset(list(CAMERA_PRESETS)[i]))
        tb.addWidget(self.camera_box)
        tb.addSeparator()
        tb.addAction(self.record)

    def update_enabled(self, has_mesh: bool, can_undo: bool, can_redo: bool) -> None:
        """Enable what needs a mesh (``has_mesh``: one is open and no load runs)."""
        for a in (
            self.save,
            self.save_as,
            self.import_controls,
            self.export_controls,
            self.export_frame,
            self.export_series,
            self.export_animation,
            self.record,
            self.reset,
            self.compute,
            *self.modes.values(),
        ):
            a.setEnabled(has_mesh)
        self.undo.setEnabled(has_mesh and can_undo)
        self.redo.setEnabled(has_mesh and can_redo)

    def show_camera(self, name: str) -> None:
        """The camera box shows preset ``name`` (chosen elsewhere, e.g. by ``--camera``)."""
        self.camera_box.setCurrentIndex(list(CAMERA_PRESETS).index(name))

    def show_help(self) -> None:
        QtWidgets.QMessageBox.information(self.win, "medideform", HELP_TEXT)

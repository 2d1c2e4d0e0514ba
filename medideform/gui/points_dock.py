"""The control-point table: label, x, y, z, hull or free; edit, delete, add, import/export.

Every edit goes through the session (one undo step each); the table redraws itself when the
session's controls part says they changed (``controls.changed``), so it never holds state of
its own.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from PyQt5 import QtCore, QtWidgets

from medideform.gui.bridge import SessionBridge

if TYPE_CHECKING:
    from medideform.session import Session

COLUMNS = ("label", "x (mm)", "y (mm)", "z (mm)", "kind")
#: Coordinates are shown to the micrometre: enough for any organ mesh in millimetres.
DECIMALS = 3
COORD_LIMIT = 1e6


class PointsDock(QtWidgets.QDockWidget):
    """Dock with the table of control points.

    Signals
    -------
    selectionChanged(int)   the row the user selected (-1 none)
    importRequested()       the window shows a file dialog and calls the session
    exportRequested()
    failed(object)          an edit the session refused (shown by the window)
    """

    selectionChanged = QtCore.pyqtSignal(int)
    importRequested = QtCore.pyqtSignal()
    exportRequested = QtCore.pyqtSignal()
    failed = QtCore.pyqtSignal(object)

    def __init__(self, session: Session, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Control points", parent)
        self.setObjectName("PointsDock")
        self.session = session
        self._updating = False
        body = QtWidgets.QWidget(self)
        lay = QtWidgets.QVBoxLayout(body)
        lay.setContentsMargins(4, 4, 4, 4)

        self.table = QtWidgets.QTableWidget(0, len(COLUMNS), body)
        self.table.setHorizontalHeaderLabels(COLUMNS)
        self.table.verticalHeader().setVisible(False)
        self.table.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectRows)
        self.table.setSelectionMode(QtWidgets.QAbstractItemView.SingleSelection)
        self.table.horizontalHeader().setSectionResizeMode(QtWidgets.QHeaderView.Stretch)
        self.table.horizontalHeader().setMinimumSectionSize(40)
        self.table.setToolTip("Double-click a cell to edit. Del removes the selected free point.")
        self.table.itemChanged.connect(self._item_changed)
        self.table.itemSelectionChanged.connect(self._selection_changed)
        lay.addWidget(self.table)

        add = QtWidgets.QHBoxLayout()
        self.add_xyz = []
        for axis in "xyz":
            sb = QtWidgets.QDoubleSpinBox(body)
            sb.setRange(-COORD_LIMIT, COORD_LIMIT)
            sb.setDecimals(DECIMALS)
            sb.setPrefix(f"{axis} ")
            sb.setSuffix(" mm")
            sb.setToolTip(f"{axis.upper()} of the new point (LPS millimetres)")
            sb.setMinimumWidth(60)  # let the dock shrink: the 3D view needs the width more
            sb.setSizePolicy(QtWidgets.QSizePolicy.Ignored, QtWidgets.QSizePolicy.Fixed)
            self.add_xyz.append(sb)
            add.addWidget(sb)
        self.add_button = QtWidgets.QPushButton("Add point", body)
        self.add_button.setToolTip("Add a free control point at the typed coordinates")
        self.add_button.clicked.connect(self.add_typed)
        add.addWidget(self.add_button)
        lay.addLayout(add)

        row = QtWidgets.QHBoxLayout()
        self.delete_button = QtWidgets.QPushButton("Delete", body)
        self.delete_button.setToolTip("Remove the selected free point (Del)")
        self.delete_button.clicked.connect(self.delete_selected)
        self.import_button = QtWidgets.QPushButton("Import…", body)
        self.import_button.clicked.connect(self.importRequested)
        self.export_button = QtWidgets.QPushButton("Export…", body)
        self.export_button.clicked.connect(self.exportRequested)
        self.import_button.setToolTip("Replace the control points by a 3D Slicer .mrk.json file")
        self.export_button.setToolTip("Write the control points as a 3D Slicer .mrk.json file")
        for b in (self.delete_button, self.import_button, self.export_button):
            row.addWidget(b)
        lay.addLayout(row)
        self.setWidget(body)

        self._del = QtWidgets.QShortcut(QtCore.Qt.Key_Delete, self.table)
        self._del.setContext(QtCore.Qt.WidgetWithChildrenShortcut)
        self._del.activated.connect(self.delete_selected)
        self.bridge = SessionBridge(self)
        self.bridge.connect(session.parts.controls.changed, self._controls_changed)

    def _controls_changed(self, _reason: str, _indices: list) -> None:
        self.refresh()

    # ------------------------------------------------------------------ session -> table
    def refresh(self) -> None:
        """Rebuild the rows from the session's controls, keeping the selection."""
        s = self.session
        self._updating = True
        try:
            sel = self.selected_row()
            if not s.has_mesh:
                self.table.setRowCount(0)
                return
            cp = s.controls
            pts = np.asarray(cp.points)
            self.table.setRowCount(len(pts))
            for i, (lab, p, hull) in enumerate(zip(cp.labels, pts, cp.is_hull, strict=False)):
                cells = [str(lab)] + [f"{v:.{DECIMALS}f}" for v in p] + ["hull" if hull else "free"]
                for j, text in enumerate(cells):
                    item = self.table.item(i, j)
                    if item is None:
                        item = QtWidgets.QTableWidgetItem()
                        self.table.setItem(i, j, item)
                    item.setText(text)
                    flags = QtCore.Qt.ItemIsSelectable | QtCore.Qt.ItemIsEnabled
                    if j < 4:
                        flags |= QtCore.Qt.ItemIsEditable
                    item.setFlags(flags)
                    if j == 4:
                        item.setToolTip(
                            "Hull points keep the organ inside the controls: move "
                            "them, they cannot be deleted"
                            if hull
                            else "Free point"
                        )
            if 0 <= sel < len(pts):
                self.table.selectRow(sel)
        finally:
            self._updating = False

    def selected_row(self) -> int:
        rows = self.table.selectionModel().selectedRows() if self.table.selectionModel() else []
        return rows[0].row() if rows else -1

    def select(self, index: int) -> None:
        """Select row ``index`` without echoing the selection back."""
        if index == self.selected_row():
            return
        self._updating = True
        try:
            if index < 0:
                self.table.clearSelection()
            else:
                self.table.selectRow(index)
                item = self.table.item(index, 0)
                if item is not None:
                    self.table.scrollToItem(item)
        finally:
            self._updating = False

    # ------------------------------------------------------------------ table -> session
    def _selection_changed(self) -> None:
        if not self._updating:
            self.selectionChanged.emit(self.selected_row())

    def _item_changed(self, item: QtWidgets.QTableWidgetItem) -> None:
        if self._updating:
            return
        i, j = item.row(), item.column()
        try:
            if j == 0:
                self.session.rename_control(i, item.text().strip())
            elif 1 <= j <= 3:
                try:
                    v = float(item.text().replace(",", "."))
                except ValueError:
                    raise ValueError(f"'{item.text()}' is not a number") from None
                if not np.isfinite(v):
                    raise ValueError("coordinates must be finite numbers")
                p = np.array(self.session.controls.points[i], dtype=np.float64)
                p[j - 1] = v
                self.session.move_control(i, p)
        except Exception as exc:
            self.failed.emit(exc)
            self.refresh()

    def edit_cell(self, row: int, column: int, text: str) -> None:
        """Type ``text`` into a cell as the user does (tests and scripts use this)."""
        self.table.item(row, column).setText(text)

    def add_typed(self) -> int:
        """Add a free point at the typed x, y, z; returns its index (-1 if refused)."""
        xyz = np.array([sb.value() for sb in self.add_xyz], dtype=np.float64)
        try:
            i = int(self.session.add_control(xyz))
        except Exception as exc:
            self.failed.emit(exc)
            return -1
        self.select(i)
        self.selectionChanged.emit(i)
        return i

    def delete_selected(self) -> None:
        i = self.selected_row()
        if i < 0:
            return
        try:
            self.session.remove_control(i)
        except Exception as exc:
            self.failed.emit(exc)

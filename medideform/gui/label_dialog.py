"""Choose the organs of a label map: one checkable row per label (value, name, volume)."""

from __future__ import annotations

from PyQt5 import QtCore, QtGui, QtWidgets

#: Labels ticked when the dialog opens: the largest ones, which are usually the organs.
PRESELECT = 1


class LabelDialog(QtWidgets.QDialog):
    """A list of a label map's labels; ``chosen()`` gives the ticked ones' names, in list order.

    Parameters
    ----------
    labelmap : medideform.io.labelmaps.LabelMap
        What ``read_labelmap`` found (no voxels).
    """

    def __init__(self, labelmap, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle(f"Organs of {labelmap.path.name}")
        self.labelmap = labelmap
        layout = QtWidgets.QVBoxLayout(self)
        layout.addWidget(
            QtWidgets.QLabel(
                "Tick the labels to make surfaces of. Several organs share one set of control "
                "points and move with one motion."
            )
        )
        self.list = QtWidgets.QListWidget()
        biggest = sorted(labelmap.segments, key=lambda s: -s.voxels)[:PRESELECT]
        for seg in labelmap.segments:
            layer = f" (layer {seg.layer})" if labelmap.layers > 1 else ""
            item = QtWidgets.QListWidgetItem(
                f"{seg.value:>4}  {seg.label}{layer}   {seg.volume_ml:,.1f} mL, {seg.voxels:,} "
                "voxels"
            )
            item.setFlags(item.flags() | QtCore.Qt.ItemIsUserCheckable)
            item.setCheckState(QtCore.Qt.Checked if seg in biggest else QtCore.Qt.Unchecked)
            item.setData(QtCore.Qt.UserRole, seg.label)
            if seg.color:
                pix = QtGui.QPixmap(12, 12)
                pix.fill(QtGui.QColor.fromRgbF(*seg.color))
                item.setIcon(QtGui.QIcon(pix))
            self.list.addItem(item)
        layout.addWidget(self.list)
        buttons = QtWidgets.QDialogButtonBox(
            QtWidgets.QDialogButtonBox.Ok | QtWidgets.QDialogButtonBox.Cancel
        )
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        self.ok = buttons.button(QtWidgets.QDialogButtonBox.Ok)
        self.list.itemChanged.connect(lambda _item: self.ok.setEnabled(bool(self.chosen())))
        layout.addWidget(buttons)
        self.resize(520, 420)

    def chosen(self) -> list[str]:
        """Names of the ticked labels (what ``--label`` takes)."""
        out = []
        for k in range(self.list.count()):
            item = self.list.item(k)
            if item.checkState() == QtCore.Qt.Checked:
                out.append(str(item.data(QtCore.Qt.UserRole)))
        return out

    def set_chosen(self, names: list[str]) -> None:
        """Tick exactly ``names`` (for scripted use and tests)."""
        for k in range(self.list.count()):
            item = self.list.item(k)
            item.setCheckState(
                QtCore.Qt.Checked if item.data(QtCore.Qt.UserRole) in names else QtCore.Qt.Unchecked
            )

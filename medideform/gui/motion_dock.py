"""Motion chooser and a parameter form generated from the motion's parameter declarations.

Each declared parameter (name, default, range, unit, help) becomes a spin box (or check box /
combo box) with its unit as suffix, its range as limits and its help as tooltip. Values go to
``session.set_motion_param`` on each committed edit; the session validates them and keeps one
undo step per parameter burst. Parameters that are not scalars (e.g. the keyframes list) are
shown read-only: they are edited by their own actions ("Record keyframe").
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from PyQt5 import QtCore, QtWidgets

from medideform.core.motion import Motion, Parameter
from medideform.gui.bridge import SessionBridge

if TYPE_CHECKING:
    from medideform.session import Session

#: Spin boxes step by this fraction of the parameter's range.
STEP_FRACTION = 0.01
NO_MOTION = "(none)"


class MotionDock(QtWidgets.QDockWidget):
    """Dock: motion combo, its parameter form, suggested controls, keyframe recording.

    Signals
    -------
    failed(object)          a value the session refused
    keyframeRequested()     the window records a keyframe at the timeline's time
    """

    failed = QtCore.pyqtSignal(object)
    keyframeRequested = QtCore.pyqtSignal()

    def __init__(self, session: Session, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Motion", parent)
        self.setObjectName("MotionDock")
        self.session = session
        self._updating = False
        self.editors: dict[str, QtWidgets.QWidget] = {}
        body = QtWidgets.QWidget(self)
        lay = QtWidgets.QVBoxLayout(body)
        lay.setContentsMargins(4, 4, 4, 4)
        self.combo = QtWidgets.QComboBox(body)
        self.combo.setToolTip("The cyclic motion played on the timeline")
        self.combo.currentIndexChanged.connect(self._motion_chosen)
        lay.addWidget(self.combo)
        self.description = QtWidgets.QLabel(body)
        self.description.setWordWrap(True)
        self.description.setStyleSheet("color: palette(mid);")
        lay.addWidget(self.description)
        self.form_host = QtWidgets.QWidget(body)
        self.form = QtWidgets.QFormLayout(self.form_host)
        self.form.setContentsMargins(0, 0, 0, 0)
        # Only the form scrolls: a long parameter list never squeezes the points table and the
        # plot, and the buttons below stay in view.
        scroll = QtWidgets.QScrollArea(body)
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QtWidgets.QFrame.NoFrame)
        scroll.setHorizontalScrollBarPolicy(QtCore.Qt.ScrollBarAlwaysOff)
        scroll.setWidget(self.form_host)
        lay.addWidget(scroll, 1)
        self.suggest_button = QtWidgets.QPushButton("Use suggested controls", body)
        self.suggest_button.setToolTip(
            "Replace the free control points by the ones this motion "
            "places for the organ (undoable)"
        )
        self.suggest_button.clicked.connect(self.use_suggested)
        lay.addWidget(self.suggest_button)
        self.keyframe_button = QtWidgets.QPushButton("Record keyframe", body)
        self.keyframe_button.setToolTip(
            "Store the current pose (deform mode) at the timeline's time in the keyframes motion"
        )
        self.keyframe_button.clicked.connect(self.keyframeRequested)
        lay.addWidget(self.keyframe_button)
        self.setWidget(body)
        self._form_for: str | None | object = object()  # no form built yet
        self.bridge = SessionBridge(self)
        self.bridge.connect(session.parts.motion.changed, self._motion_changed)

    def _motion_changed(self, _name: str | None, _params: dict) -> None:
        self.refresh()

    # ------------------------------------------------------------------ session -> form
    def refresh_motions(self) -> None:
        self._updating = True
        try:
            self.combo.clear()
            self.combo.addItem(NO_MOTION, None)
            try:
                names = self.session.motion_names()
            except Exception as exc:
                names = []
                self.failed.emit(exc)
            for name in names:
                self.combo.addItem(name, name)
        finally:
            self._updating = False
        self.refresh()

    def refresh(self) -> None:
        """Show the session's motion and parameter values (rebuilding the form if needed)."""
        s = self.session
        motion = s.motion
        name = None if motion is None else motion.name
        self._updating = True
        try:
            idx = self.combo.findData(name) if name is not None else 0
            self.combo.setCurrentIndex(max(idx, 0))
            if self._form_for != name:
                self._build_form(motion)
                self._form_for = name
            values = s.motion_params
            for key, w in self.editors.items():
                if key in values:
                    self._set_value(w, values[key])
            title = motion.title if motion is not None else ""
            desc = motion.description if motion is not None else ""
            # The first sentence only: the form needs the room; the whole text is the tooltip.
            short = desc.split(". ")[0].rstrip(".") + "." if desc else ""
            self.description.setText(
                f"<b>{title}</b><br>{short}"
                if motion is not None
                else "No motion: the organ stays at rest."
            )
            self.description.setToolTip(desc)
            self.suggest_button.setEnabled(s.has_mesh)
        finally:
            self._updating = False

    def _build_form(self, motion: Motion | None) -> None:
        while self.form.rowCount():
            self.form.removeRow(0)
        self.editors = {}
        if motion is None:
            return
        for p in motion.parameters:
            w = self._editor(p)
            tip = p.help
            if p.minimum is not None and p.maximum is not None:
                tip = f"{tip}\nRange {p.minimum} to {p.maximum} {p.unit}".strip()
            w.setToolTip(tip)
            lab = QtWidgets.QLabel(p.name.replace("_", " "))
            lab.setToolTip(tip)
            self.form.addRow(lab, w)
            self.editors[p.name] = w

    def _editor(self, p: Parameter) -> QtWidgets.QWidget:
        key, default, unit, kind = p.name, p.default, p.unit, p.kind
        lo, hi = p.minimum, p.maximum
        if kind == "choice":
            w = QtWidgets.QComboBox()
            for c in p.choices:
                w.addItem(str(c), c)
            w.currentIndexChanged.connect(lambda _i, k=key, w=w: self._commit(k, w.currentData()))
            return w
        if kind == "bool":
            w = QtWidgets.QCheckBox()
            w.toggled.connect(lambda v, k=key: self._commit(k, bool(v)))
            return w
        if kind == "int":
            w = QtWidgets.QSpinBox()
            w.setRange(
                int(lo) if lo is not None else -(10**9), int(hi) if hi is not None else 10**9
            )
            if unit:
                w.setSuffix(f" {unit}")
            w.setKeyboardTracking(False)
            w.valueChanged.connect(lambda v, k=key: self._commit(k, int(v)))
            return w
        if kind == "float":
            w = QtWidgets.QDoubleSpinBox()
            lo_f = float(lo) if lo is not None else -1e9
            hi_f = float(hi) if hi is not None else 1e9
            w.setRange(lo_f, hi_f)
            span = hi_f - lo_f if lo is not None and hi is not None else abs(float(default or 1.0))
            step = span * STEP_FRACTION
            # The step's first significant digit (at least 2): a fraction of 0..0.9 shows 0.600.
            decimals = max(2, min(6, -int(math.floor(math.log10(step))) if step > 0 else 3))
            w.setDecimals(decimals)
            w.setSingleStep(step)
            if unit:
                w.setSuffix(f" {unit}")
            w.setKeyboardTracking(False)
            w.valueChanged.connect(lambda v, k=key: self._commit(k, float(v)))
            return w
        # json: lists and other structured values, shown, edited by their own actions.
        w = QtWidgets.QLabel()
        w.setProperty("readonly", True)
        return w

    @staticmethod
    def _set_value(w: QtWidgets.QWidget, value: Any) -> None:
        w.blockSignals(True)
        try:
            if isinstance(w, QtWidgets.QComboBox):
                w.setCurrentIndex(max(0, w.findData(value)))
            elif isinstance(w, QtWidgets.QCheckBox):
                w.setChecked(bool(value))
            elif isinstance(w, (QtWidgets.QSpinBox, QtWidgets.QDoubleSpinBox)):
                w.setValue(value)
            elif isinstance(w, QtWidgets.QLabel):
                n = len(value) if isinstance(value, (list, tuple)) else None
                w.setText(f"{n} recorded" if n is not None else str(value))
        finally:
            w.blockSignals(False)

    # ------------------------------------------------------------------ form -> session
    def _motion_chosen(self, _index: int) -> None:
        if self._updating:
            return
        name = self.combo.currentData()
        try:
            self.session.set_motion(name)
        except Exception as exc:
            self.failed.emit(exc)
            self.refresh()

    def _commit(self, key: str, value: Any) -> None:
        if self._updating:
            return
        try:
            self.session.set_motion_param(key, value)
        except Exception as exc:
            self.failed.emit(exc)
            self.refresh()

    def set_param(self, key: str, value: Any) -> None:
        """Type ``value`` into the parameter's editor as a user does (scripts and tests)."""
        self._set_value(self.editors[key], value)
        self._commit(key, value)

    def use_suggested(self) -> None:
        try:
            n = self.session.use_suggested_controls()
        except Exception as exc:
            self.failed.emit(exc)
            return
        self.window().statusBar().showMessage(f"{n} suggested control points placed.", 5000)

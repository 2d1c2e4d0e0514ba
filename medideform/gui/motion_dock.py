"""Motion chooser and a parameter form generated from the motion's parameter declarations.

Each declared parameter (name, default, range, unit, help) becomes a spin box (or check box /
combo box) with its unit as suffix, its range as limits and its help as tooltip. Values go to
``session.set_motion_param`` on each committed edit; the session validates them and keeps one
undo step per parameter burst. Parameters that are not scalars (e.g. the keyframes list) are
shown read-only: they are edited by their own actions ("Record keyframe").
"""

from __future__ import annotations

import math
from typing import Any

from PyQt5 import QtCore, QtWidgets

#: Spin boxes step by this fraction of the parameter's range.
STEP_FRACTION = 0.01
NO_MOTION = "(none)"


def _attr(p: Any, *names: str, default: Any = None) -> Any:
    """First present attribute (or mapping key) of a parameter declaration."""
    for n in names:
        if isinstance(p, dict) and n in p:
            return p[n]
        if hasattr(p, n):
            return getattr(p, n)
    return default


def declared_parameters(motion: Any) -> list[Any]:
    """The motion's parameter declarations as a list (whatever container the plugin used)."""
    params = _attr(motion, "parameters", "params", default=()) or ()
    if callable(params):
        params = params()
    if isinstance(params, dict):
        out = []
        for k, v in params.items():
            if isinstance(v, dict):
                v = {"name": k, **v}
            elif _attr(v, "name") is None:
                v = {"name": k, "default": v}
            out.append(v)
        return out
    return list(params)


def param_range(p: Any) -> tuple[float | None, float | None]:
    rng = _attr(p, "range", "bounds")
    lo = _attr(p, "min", "minimum", "lo", "low")
    hi = _attr(p, "max", "maximum", "hi", "high")
    if rng is not None and len(rng) == 2:
        lo, hi = rng
    return lo, hi


class MotionDock(QtWidgets.QDockWidget):
    """Dock: motion combo, its parameter form, suggested controls, keyframe recording.

    Signals
    -------
    failed(object)          a value the session refused
    keyframeRequested()     the window records a keyframe at the timeline's time
    """

    failed = QtCore.pyqtSignal(object)
    keyframeRequested = QtCore.pyqtSignal()

    def __init__(self, session: Any, parent: QtWidgets.QWidget | None = None) -> None:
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
        name = None if motion is None else _attr(motion, "name")
        self._updating = True
        try:
            idx = self.combo.findData(name) if name is not None else 0
            self.combo.setCurrentIndex(max(idx, 0))
            if getattr(self, "_form_for", object()) != name:
                self._build_form(motion)
                self._form_for = name
            values = s.motion_params
            for key, w in self.editors.items():
                if key in values:
                    self._set_value(w, values[key])
            title = _attr(motion, "title", default=name) if motion is not None else ""
            desc = _attr(motion, "description", default="") if motion is not None else ""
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

    def _build_form(self, motion: Any) -> None:
        while self.form.rowCount():
            self.form.removeRow(0)
        self.editors = {}
        if motion is None:
            return
        for p in declared_parameters(motion):
            key = str(_attr(p, "name"))
            w = self._editor(p)
            if w is None:
                continue
            label = _attr(p, "label", "title", default=key.replace("_", " "))
            unit = _attr(p, "unit", "units", default="") or ""
            lo, hi = param_range(p)
            tip = _attr(p, "help", "doc", "description", default="") or ""
            if lo is not None and hi is not None:
                tip = f"{tip}\nRange {lo} to {hi} {unit}".strip()
            w.setToolTip(tip)
            lab = QtWidgets.QLabel(str(label))
            lab.setToolTip(tip)
            self.form.addRow(lab, w)
            self.editors[key] = w

    def _editor(self, p: Any) -> QtWidgets.QWidget | None:
        key = str(_attr(p, "name"))
        default = _attr(p, "default")
        choices = _attr(p, "choices", "options")
        unit = _attr(p, "unit", "units", default="") or ""
        lo, hi = param_range(p)
        kind = _attr(p, "kind", "type", default=None)
        if kind is None:  # no declared kind: infer it from the default's type
            kind = (
                "bool"
                if isinstance(default, bool)
                else "int"
                if isinstance(default, int)
                else "float"
                if isinstance(default, float)
                else "other"
            )
        kind = {bool: "bool", int: "int", float: "float"}.get(kind, kind)
        if choices:
            w = QtWidgets.QComboBox()
            for c in choices:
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
            decimals = max(1, min(6, 2 - int(math.floor(math.log10(step))) if step > 0 else 3))
            w.setDecimals(decimals)
            w.setSingleStep(step)
            if unit:
                w.setSuffix(f" {unit}")
            w.setKeyboardTracking(False)
            w.valueChanged.connect(lambda v, k=key: self._commit(k, float(v)))
            return w
        # Lists and other structured values: shown, edited by their own actions.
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

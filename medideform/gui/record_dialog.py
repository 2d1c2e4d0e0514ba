"""Record a video of the motion: MP4 or GIF, fps, cycles, any frame size (larger than the window).

The recording runs in a separate process, ``medideform animate SESSION.mdf.json --video ...
--progress-lines``, started with ``QProcess``: the window stays fully usable (a second pyvista
plotter inside the Qt application can freeze the interactor), progress comes back as lines
``progress DONE TOTAL`` on its stdout, and Cancel sends SIGINT so the command removes its
half-written file.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
from pathlib import Path
from typing import Any

from PyQt5 import QtCore, QtWidgets

from medideform.limits import DEFAULT_FPS, DEFAULT_FRAME_SIZE, FRAME_SIDE_STEP, MAX_FRAME_SIDE

log = logging.getLogger("medideform.gui")

DEFAULT_SIZE = DEFAULT_FRAME_SIZE
DEFAULT_CYCLES = 2.0
#: Playback speed: 1 = real time (the video lasts cycles x period).
DEFAULT_SPEED = 1.0
SPEED_RANGE = (0.1, 10.0)
SIZE_STEP = FRAME_SIDE_STEP
MAX_SIDE = MAX_FRAME_SIDE
#: After Cancel, the process gets this long to clean up before it is killed.
CANCEL_GRACE_MS = 5000


class RecordJob(QtCore.QObject):
    """One ``medideform animate`` process writing a video.

    Signals
    -------
    progress(int, int)
    finished(bool, str)   success, and a one-line message (the path or the error)
    """

    progress = QtCore.pyqtSignal(int, int)
    finished = QtCore.pyqtSignal(bool, str)
    phaseChanged = QtCore.pyqtSignal(str)

    def __init__(
        self,
        session_file: Path,
        out: Path,
        *,
        fps: int,
        cycles: float,
        size: tuple[int, int],
        speed: float = DEFAULT_SPEED,
        options: list[str] | None = None,
        parent: QtCore.QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self.out = Path(out)
        self.session_file = Path(session_file)
        # --fps without --frames: the recorder samples cycles x period / speed x fps frames
        # and plays them so the video lasts cycles x period / speed seconds.
        self.args = [
            "-m",
            "medideform",
            "animate",
            str(session_file),
            "--video",
            str(out),
            "--fps",
            str(int(fps)),
            "--cycles",
            f"{float(cycles):g}",
            "--speed",
            repr(float(speed)),
            "--size",
            f"{size[0]}x{size[1]}",
            "--progress-lines",
            *(options or []),
        ]
        self.proc = QtCore.QProcess(self)
        self.proc.setProcessChannelMode(QtCore.QProcess.SeparateChannels)
        self.proc.readyReadStandardOutput.connect(self._read_stdout)
        self.proc.finished.connect(self._done)
        self.proc.errorOccurred.connect(self._error)
        self._buf = b""
        self._cancelled = False
        self._ended = False
        self.done_frames = 0
        self.total_frames = 0
        self.phase = "starting"

    def start(self) -> None:
        env = QtCore.QProcessEnvironment.systemEnvironment()
        env.insert("PYTHONUNBUFFERED", "1")
        self.proc.setProcessEnvironment(env)
        log.info("recording: %s %s", sys.executable, " ".join(self.args))
        self.proc.start(sys.executable, self.args)

    @property
    def running(self) -> bool:
        return self.proc.state() != QtCore.QProcess.NotRunning

    def cancel(self) -> None:
        if not self.running:
            return
        self._cancelled = True
        pid = int(self.proc.processId())
        try:
            os.kill(pid, signal.SIGINT)  # the command cleans up its temporary file on Ctrl-C
        except OSError:
            self.proc.kill()
        QtCore.QTimer.singleShot(CANCEL_GRACE_MS, self._kill_if_running)

    def _kill_if_running(self) -> None:
        if self.running:
            self.proc.kill()

    def _read_stdout(self) -> None:
        self._buf += bytes(self.proc.readAllStandardOutput())
        *lines, self._buf = self._buf.split(b"\n")
        for raw in lines:
            parts = raw.decode("utf-8", "replace").split()
            if len(parts) == 2 and parts[0] == "phase":
                self.phase = parts[1]  # "weights" (vertices), then "frames"
                self.phaseChanged.emit(self.phase)
            elif len(parts) == 3 and parts[0] == "progress":
                try:
                    done, total = int(parts[1]), int(parts[2])
                except ValueError:
                    continue
                if self.phase != "weights":
                    self.done_frames, self.total_frames = done, total
                self.progress.emit(done, total)

    def _error(self, err: QtCore.QProcess.ProcessError) -> None:
        if err == QtCore.QProcess.FailedToStart:
            self._finish(False, "could not start the recorder process")

    def _done(self, code: int, _status: QtCore.QProcess.ExitStatus) -> None:
        self._read_stdout()
        err = bytes(self.proc.readAllStandardError()).decode("utf-8", "replace")
        if self._cancelled:
            self._finish(False, "Recording cancelled.")
        elif code == 0 and self.out.exists():
            self._finish(True, str(self.out))
        else:
            lines = [ln.strip() for ln in err.splitlines() if ln.strip()]
            msg = next(
                (ln.split("error:", 1)[1].strip() for ln in reversed(lines) if "error:" in ln), None
            )
            if msg is None:
                log.error("recorder failed (exit %s):\n%s", code, err)
                msg = f"the recorder stopped with exit code {code}; details are in the log"
            self._finish(False, msg)
        try:
            self.session_file.unlink()
        except OSError:
            pass

    def _finish(self, ok: bool, msg: str) -> None:
        if not self._ended:
            self._ended = True
            self.finished.emit(ok, msg)


class RecordDialog(QtWidgets.QDialog):
    """Video settings, a progress bar, Record and Cancel; never modal, so the window stays usable.

    Parameters
    ----------
    save_session : callable(Path) -> None
        Writes the current session to the given file (the recorder reads it).
    """

    recorded = QtCore.pyqtSignal(str)
    failed = QtCore.pyqtSignal(str)

    def __init__(
        self,
        save_session: Any,
        default_dir: Path,
        parent: QtWidgets.QWidget | None = None,
        work_dir: Path | None = None,
        cache_dir: Path | None = None,
    ) -> None:
        super().__init__(parent)
        self.setWindowTitle("Record video")
        self.setModal(False)
        self._save_session = save_session
        self._work_dir = Path(work_dir or default_dir)
        self._cache_dir = cache_dir
        self.job: RecordJob | None = None
        form = QtWidgets.QFormLayout()
        path_row = QtWidgets.QHBoxLayout()
        self.path_edit = QtWidgets.QLineEdit(str(Path(default_dir) / "medideform.mp4"))
        browse = QtWidgets.QPushButton("…")
        browse.clicked.connect(self._browse)
        path_row.addWidget(self.path_edit, 1)
        path_row.addWidget(browse)
        form.addRow("File", path_row)
        self.format_box = QtWidgets.QComboBox()
        self.format_box.addItem("MP4 (H.264)", ".mp4")
        self.format_box.addItem("GIF", ".gif")
        self.format_box.currentIndexChanged.connect(self._format_changed)
        form.addRow("Format", self.format_box)
        self.fps = QtWidgets.QSpinBox()
        self.fps.setRange(1, 120)
        self.fps.setValue(DEFAULT_FPS)
        self.fps.setSuffix(" fps")
        form.addRow("Frame rate", self.fps)
        self.cycles = QtWidgets.QDoubleSpinBox()
        self.cycles.setRange(0.1, 100.0)
        self.cycles.setDecimals(2)
        self.cycles.setValue(DEFAULT_CYCLES)
        self.cycles.setToolTip("How many motion cycles the video shows (it loops seamlessly)")
        form.addRow("Cycles", self.cycles)
        self.speed = QtWidgets.QDoubleSpinBox()
        self.speed.setRange(*SPEED_RANGE)
        self.speed.setDecimals(2)
        self.speed.setSingleStep(0.25)
        self.speed.setValue(DEFAULT_SPEED)
        self.speed.setSuffix(" x")
        self.speed.setToolTip(
            "Playback speed: 1 x plays the motion in real time (the video "
            "lasts cycles x period), 0.5 x in slow motion"
        )
        form.addRow("Speed", self.speed)
        size_row = QtWidgets.QHBoxLayout()
        self.width_box = QtWidgets.QSpinBox()
        self.height_box = QtWidgets.QSpinBox()
        for box, v in ((self.width_box, DEFAULT_SIZE[0]), (self.height_box, DEFAULT_SIZE[1])):
            box.setRange(SIZE_STEP, MAX_SIDE)
            box.setSingleStep(SIZE_STEP)
            box.setValue(v)
            box.setSuffix(" px")
            box.setToolTip(
                "Frames are rendered off-screen: any size, also larger than the window "
                f"(rounded to multiples of {SIZE_STEP})"
            )
            size_row.addWidget(box)
        form.addRow("Size", size_row)
        self.heatmap = QtWidgets.QCheckBox("Displacement heat map")
        self.ghost = QtWidgets.QCheckBox("Rest-pose ghost")
        # Off by default: the eight hull points sit far outside the organ and widen the frame.
        self.hull = QtWidgets.QCheckBox("Hull points (as in the window)")
        form.addRow("", self.heatmap)
        form.addRow("", self.ghost)
        form.addRow("", self.hull)
        self.progress = QtWidgets.QProgressBar()
        self.progress.setRange(0, 1)
        self.progress.setValue(0)
        self.status = QtWidgets.QLabel("")
        self.status.setWordWrap(True)
        self.record_button = QtWidgets.QPushButton("Record")
        self.record_button.setDefault(True)
        self.record_button.clicked.connect(self.start)
        self.cancel_button = QtWidgets.QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        self.cancel_button.clicked.connect(self.cancel)
        close = QtWidgets.QPushButton("Close")
        close.clicked.connect(self.hide)
        buttons = QtWidgets.QHBoxLayout()
        buttons.addStretch(1)
        for b in (self.record_button, self.cancel_button, close):
            buttons.addWidget(b)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addLayout(form)
        lay.addWidget(self.progress)
        lay.addWidget(self.status)
        lay.addLayout(buttons)

    def _browse(self) -> None:
        ext = self.format_box.currentData()
        path, _ = QtWidgets.QFileDialog.getSaveFileName(
            self, "Save video", self.path_edit.text(), f"Video (*{ext})"
        )
        if path:
            self.path_edit.setText(path)

    def _format_changed(self, _i: int) -> None:
        ext = self.format_box.currentData()
        p = Path(self.path_edit.text() or "medideform")
        self.path_edit.setText(str(p.with_suffix(ext)))

    @property
    def running(self) -> bool:
        return self.job is not None and self.job.running

    def size(self) -> tuple[int, int]:  # type: ignore[override]
        def r(v: int) -> int:
            return max(SIZE_STEP, int(round(v / SIZE_STEP)) * SIZE_STEP)

        return r(self.width_box.value()), r(self.height_box.value())

    def start(self) -> RecordJob | None:
        """Write the session to a temporary file and start the recorder process."""
        if self.running:
            return self.job
        out = Path(self.path_edit.text()).expanduser()
        if out.suffix.lower() not in (".mp4", ".gif"):
            out = out.with_suffix(self.format_box.currentData())
            self.path_edit.setText(str(out))
        if not out.parent.is_dir():
            self.failed.emit(f"the folder {out.parent} does not exist; choose another file")
            return None
        self._work_dir.mkdir(parents=True, exist_ok=True)
        tmp = self._work_dir / f"record-{os.getpid()}-{id(self)}.mdf.json"
        try:
            self._save_session(tmp)
        except Exception as exc:
            from medideform.gui.errors import one_line

            self.failed.emit(one_line(exc))
            return None
        opts = []
        if self._cache_dir is not None:  # the window's weights are reused, not recomputed
            opts += ["--cache-dir", str(self._cache_dir)]
        if self.heatmap.isChecked():
            opts.append("--heatmap")
        if self.ghost.isChecked():
            opts.append("--ghost")
        if self.hull.isChecked():
            opts.append("--show-hull")
        self.job = RecordJob(
            tmp,
            out,
            fps=self.fps.value(),
            cycles=self.cycles.value(),
            size=self.size(),
            speed=self.speed.value(),
            options=opts,
            parent=self,
        )
        self.job.progress.connect(self._progress)
        self.job.finished.connect(self._finished)
        self.progress.setRange(0, 0)  # busy until the first progress line (weights, start-up)
        self.status.setText("Starting the recorder…")
        self.record_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self.job.start()
        return self.job

    def cancel(self) -> None:
        if self.job is not None:
            self.status.setText("Cancelling…")
            self.job.cancel()

    def _progress(self, done: int, total: int) -> None:
        self.progress.setRange(0, max(total, 1))
        self.progress.setValue(done)
        if self.job is not None and self.job.phase == "weights":
            self.status.setText(f"Weights: {done:,} of {total:,} vertices")
        else:
            self.status.setText(f"Frame {done} of {total}")

    def _finished(self, ok: bool, msg: str) -> None:
        self.record_button.setEnabled(True)
        self.cancel_button.setEnabled(False)
        self.progress.setRange(0, 1)
        self.progress.setValue(1 if ok else 0)
        if ok:
            self.status.setText(f"Saved {msg}")
            self.recorded.emit(msg)
        else:
            self.status.setText(msg)
            if msg != "Recording cancelled.":
                self.failed.emit(msg)

"""The heartbeat's ejection fraction is the mesh's: solved on a snapshot, cached, reported."""

from __future__ import annotations

import json

import numpy as np
import pytest

from medideform.ejection import CalibrationCache, sample_times
from medideform.errors import Cancelled
from medideform.metrics import VolumeMeter
from medideform.session import Session, metrics_csv_text


@pytest.fixture
def heart(session):
    session.set_motion("heartbeat")
    session.use_suggested_controls()
    session.compute_weights()
    return session


def independent_ef(s, samples: int = 60) -> float:
    """(EDV - ESV) / EDV from the per-frame volumes the metrics report, frame by frame."""
    vols = [
        s.metrics(s.deformed_points(t=float(t)))["volume_ml"]
        for t in sample_times(s.period, samples)
    ]
    return (max(vols) - min(vols)) / max(vols)


@pytest.mark.parametrize("asked", [0.3, 0.6])
def test_the_mesh_ejects_what_is_asked(heart, asked):
    heart.set_motion_param("ejection_fraction", asked)
    produced, requested = heart.ejection_fraction()
    assert requested == pytest.approx(asked)
    assert produced == pytest.approx(asked, abs=0.01)
    assert independent_ef(heart) == pytest.approx(asked, abs=0.01)
    cal = heart.calibration
    assert cal is not None and cal.limit == "" and cal.note() == ""
    # The controls contract more than the mesh between them and the fixed hull.
    assert heart.controls_ejection_fraction() > asked + 0.05
    assert heart.motion_params["ejection_fraction"] == pytest.approx(asked)  # never rewritten


def test_controls_basis_is_the_controls_configuration(heart):
    heart.set_motion_param("ejection_basis", "controls")
    heart.set_motion_param("ejection_fraction", 0.5)
    assert heart.calibration is None
    produced, _ = heart.ejection_fraction()
    assert produced < 0.45  # the mesh follows its controls only part of the way
    assert heart.controls_ejection_fraction() == pytest.approx(0.5, abs=0.03)


def test_out_of_reach_uses_and_reports_the_most_the_mesh_ejects(heart):
    top = heart.motion.parameter("ejection_fraction").maximum
    heart.set_motion_param("ejection_fraction", top)
    cal = heart.calibrate_ejection()
    assert heart.calibration == cal
    assert cal.limit == "max" and cal.controls == pytest.approx(top)
    assert 0.3 < cal.produced < top - 0.05  # the ball between the controls and hull ejects less
    assert heart.ejection_fraction()[0] == pytest.approx(cal.produced, abs=1e-9)
    assert "at most" in cal.note() and "\n" not in cal.note()
    # Nothing is reachable beyond it: the mesh's EF grows with the controls' one.
    heart.set_motion_param("ejection_fraction", cal.produced - 0.05)
    assert heart.calibrate_ejection().controls < top


def test_the_job_is_a_snapshot_and_the_session_never_swaps_state(heart):
    heart.set_motion_param("ejection_fraction", 0.45)
    job = heart.calibration_job()
    assert job is not None
    assert heart.calibration_job() is None  # already being solved
    # While it runs, the user edits and the motion plays a provisional contraction: nothing
    # is solved on this thread and the state stays what the user set.
    heart.set_motion_param("rate", 90)
    pending = heart.calibration_job()
    heart.controls_at(0.3)
    assert heart.calibration is None
    cal = job.run()
    assert heart.motion_params["rate"] == 90 and heart.motion_params["ejection_fraction"] == 0.45
    heart.install_calibration(job.key, cal)
    assert cal.produced == pytest.approx(0.45, abs=0.01)
    heart.install_calibration(pending.key, pending.run())
    assert heart.calibration is not None
    assert heart.ejection_fraction()[0] == pytest.approx(0.45, abs=0.01)


def test_a_running_solve_stops_when_asked_and_leaves_nothing(heart):
    # A closing window (or a newer edit) stops the worker between two measurements.
    heart.set_motion_param("ejection_fraction", 0.5)
    job = heart.calibration_job()
    asked = []

    def keep_going() -> bool:
        asked.append(1)
        return len(asked) < 3

    with pytest.raises(Cancelled):
        job.run(keep_going)
    assert len(asked) == 3  # stopped at the third measurement, not at the end of the solve
    heart.install_calibration(job.key, None)  # hand the cancelled job back: clears its mark
    assert heart.calibration is None
    assert job.cache is None or job.cache.get(job.key) is None  # nothing cached half-solved
    done = heart.calibration_job()
    assert done is not None and done.run().produced == pytest.approx(0.5, abs=0.01)


def test_a_second_session_reads_the_calibration_from_the_cache(heart, ball_path, tmp_path):
    first = heart.calibrate_ejection()
    files = list((tmp_path / "cache").glob("ef-*.json"))
    assert len(files) == 1
    # Plant another value that is true of its controls: the next session must take it from
    # the file (one check) instead of solving again.
    data = json.loads(files[0].read_text())
    planted = 0.5 * first.controls
    again = Session(cache_dir=tmp_path / "cache")
    again.open_mesh(ball_path)
    again.set_motion("heartbeat")
    again.use_suggested_controls()
    again.compute_weights()
    job = again.calibration_job()
    from medideform.ejection import controls_over_cycle, mesh_ejection_fraction

    frames = controls_over_cycle(
        job.motion,
        job.rest_controls,
        job.is_hull,
        job.motion.with_controls_ejection(job.params, planted),
        sample_times(job.motion.period(job.params)),
    )
    data.update(controls=planted, produced=mesh_ejection_fraction(job.meter, job.weights, frames))
    files[0].write_text(json.dumps(data))
    assert job.run().controls == pytest.approx(planted)
    # A damaged file costs a solve, never a wrong number.
    files[0].write_text("{not json")
    assert job.run().controls == pytest.approx(first.controls)
    assert CalibrationCache(tmp_path / "cache").get(job.key).controls == pytest.approx(
        first.controls
    )


def test_vectorised_volumes_equal_the_per_frame_ones(heart):
    meter = VolumeMeter(heart.faces, len(heart.rest_points))
    frames = np.stack([heart.deformed_points(t=t) for t in np.linspace(0, heart.period, 7)])
    np.testing.assert_allclose(
        meter.volumes_mm3(frames), [meter.volume_mm3(f) for f in frames], rtol=1e-12
    )


def test_csv_carries_the_controls_ejection_fraction(heart):
    rows = heart.metrics_rows([0.0, 0.2])
    text = metrics_csv_text(rows, heart.ejection_fraction(), heart.controls_ejection_fraction())
    header, first, _ = text.strip().splitlines()
    cells = dict(zip(header.split(","), first.split(","), strict=True))
    assert float(cells["ejection_fraction_produced_pct"]) == pytest.approx(60.0, abs=1.0)
    assert float(cells["ejection_fraction_requested_pct"]) == pytest.approx(60.0)
    assert float(cells["ejection_fraction_controls_pct"]) > 65.0

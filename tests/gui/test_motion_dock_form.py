"""The motion dock's form on a real window: each number shows the digits its step needs."""

from __future__ import annotations

from gui_helpers import open_and_wait


def test_parameters_show_the_digits_of_their_step(qtbot, window, liver) -> None:
    open_and_wait(qtbot, window, liver, motion="heartbeat")
    editors = window.motion_dock.editors
    # A fraction of 0..0.9 steps by 0.009: three decimals, not five ("0.60000").
    assert editors["ejection_fraction"].text() == "0.600"
    assert editors["longitudinal_shortening"].text() == "0.150"
    # A rate of 30..200 bpm steps by 1.7: two decimals at least, and its unit.
    assert editors["rate"].text() == "72.00 bpm"
    # What the user types reaches the motion unrounded at the shown precision.
    window.motion_dock.set_param("ejection_fraction", 0.55)
    assert window.session.motion_params["ejection_fraction"] == 0.55
    assert editors["ejection_fraction"].text() == "0.550"

"""The volume plot's axis ends: the decimals the range needs, and a still organ's flat line."""

from __future__ import annotations

from medideform.gui.plot import axis_label


def test_axis_labels_have_the_decimals_their_range_needs():
    # A breathing organ's volume changes by tenths of a percent, a heartbeat's by tens.
    assert axis_label(0.44, 0.5) == "+0.44"
    assert axis_label(-2.8, 3.1) == "-2.8"
    assert axis_label(-66.0, 72.0) == "-66" and axis_label(6.6, 72.0) == "+7"
    assert axis_label(0.0, 72.0) == "0" and axis_label(-0.0001, 0.5) == "0"


def test_a_still_organ_plots_a_flat_line_in_the_middle(qtbot):
    import numpy as np

    from medideform.gui.plot import VolumePlot

    plot = VolumePlot()
    qtbot.addWidget(plot)
    plot.set_curve(np.linspace(0, 1, 30), np.full(30, 1e-12))  # rounding noise only
    assert plot._range() == (-1.0, 1.0)
    plot.set_curve(np.linspace(0, 1, 30), np.linspace(0.0, -2.8, 30))
    lo, hi = plot._range()
    assert lo < -2.8 and hi > 0.0 and hi - lo < 4.0

"""History plots mark the slack intervals and every hinge's latch."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ccl_opt.study.output.plots import history_figure


def _history():
    t = np.linspace(0, 10, 200)
    return pd.DataFrame({"t_s": t, "theta1_deg": 90 - 9 * t, "theta2_deg": -180 + 18 * t,
                         "dF_ccl1_N": np.sin(t), "async_ccl1_deg": 0.1 * np.sin(t)})


def test_slack_intervals_and_latches_are_drawn():
    slack = pd.DataFrame({"ccl": [1, 1], "t_start_s": [2.0, 5.0], "t_end_s": [3.0, 5.5]})
    latches = pd.DataFrame({"hinge": [1, 2], "t_latch_s": [9.9, 10.0]})
    fig = history_figure(_history(), [2.0], 2.5, "x", slack=slack, latches=latches)
    ax = fig.axes
    # one shaded span per interval on the dF and async panels, none on the angle panel
    assert len(ax[0].patches) == 0 and len(ax[1].patches) == 2 and len(ax[2].patches) == 2
    spans = sorted(tuple(round(float(x), 6) for x in (p.get_x(), p.get_x() + p.get_width())) for p in ax[1].patches)
    assert spans == [(2.0, 3.0), (5.0, 5.5)]
    for a in ax:  # a dotted line at every latch
        xs = sorted(round(float(l.get_xdata()[0]), 6) for l in a.lines if l.get_linestyle() == ":")
        assert xs == [9.9, 10.0]
    plain = history_figure(_history(), [2.0], 2.5, "x")
    assert all(len(a.patches) == 0 for a in plain.axes)

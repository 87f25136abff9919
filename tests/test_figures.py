"""Figures worth looking at: the hours curve on a log axis with the paper's range marked and its
legend off the data; the what-if figure with no plan hidden under another and one legend."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg

from selfd.labelers.figure import plot_whatif, side_by_side
from selfd.report.curves import hours_figure, paper_hours

RUNS = pd.DataFrame({"run_id": list("abcdef"), "start_time": range(6), "tags.hours": ["1", "1", "3", "3", "5", "5"],
                     "tags.seed": ["0", "1"] * 3, "tags.profile": "smoke", "tags.data": "synthetic",
                     "metrics.waymo/all/ade": [2.0, 2.2, 1.5, 1.6, 1.0, 1.1],
                     "metrics.argoverse/all/ade": [1.9, 2.0, 1.4, 1.5, 1.2, 1.2],
                     "metrics.waymo/all/fde": [4.0, 4.4, 3.0, 3.1, 2.0, 2.2],
                     "metrics.argoverse/all/fde": [3.9, 4.0, 2.9, 3.0, 2.1, 2.2]})


def _inside(inner, outer) -> bool:
    return inner.x0 >= outer.x0 and inner.x1 <= outer.x1 and inner.y0 >= outer.y0 and inner.y1 <= outer.y1


def test_hours_curve_log_axis_ticks_at_the_hours_run_and_the_paper_range_marked():
    fig = hours_figure(RUNS)
    low, high = paper_hours()
    assert (low, high) == (10.0, 100.0)
    for ax in fig.axes:
        assert ax.get_xscale() == "log"
        assert list(ax.get_xticks()) == [1.0, 3.0, 5.0] and [t.get_text() for t in ax.get_xticklabels()] == ["1", "3", "5"]
        left, right = ax.get_xlim()
        assert left < 1.0 and right > 100.0  # the runs and the paper's range both in view
        spans = [p for p in ax.patches if "paper's range" in p.get_label()]
        assert len(spans) == 1 and ax.get_legend() is None
        xs = [np.asarray(c.lines[0].get_xdata(), float) for c in ax.containers]  # each target's error-bar line
        assert len(xs) == 2 and not np.allclose(xs[0], xs[1])  # two targets' error bars side by side
    legend = fig.legends[0]
    assert [t.get_text() for t in legend.get_texts()] == ["Argoverse", "Waymo", "paper's range (10-100 h)"]
    assert legend.get_title().get_text() == "smoke, synthetic world 0"  # every line's group, said once
    fig.canvas.draw()
    box = legend.get_window_extent()
    assert all(box.y1 <= ax.get_window_extent().y0 for ax in fig.axes)  # below every panel, not over data


class _Labels(SimpleNamespace):
    def __len__(self):
        return len(self.frames)


def _fan() -> _Labels:
    """One frame, six queries: forward at 2, 6, 10 m/s along one straight path, left and right."""
    t = np.arange(1, 6)[:, None] * 0.5
    straight = [np.hstack([v * t, 0 * t]) for v in (2.0, 6.0, 10.0)]
    turns = [np.hstack([6 * t, 0.4 * (6 * t) ** 1.2 * s]) for s in (1, -1)]
    return _Labels(frames=np.zeros(5, int), speeds=np.array([2.0, 6.0, 10.0, 6.0, 6.0], np.float32),
                   commands=np.array([1, 1, 1, 0, 2]), waypoints=np.array(straight + turns, np.float32))


def test_plans_along_one_path_are_drawn_side_by_side():
    up = np.array([[0.0, 0.0], [0.0, 5.0], [0.0, 10.0]])
    assert np.allclose(side_by_side(up, 1.0, 0.3), up + [[-0.3, 0.0]])  # the normal of a path up the page
    assert np.allclose(side_by_side(up, 0.0, 0.3), up)


def test_whatif_figure_shows_every_plan_and_keeps_its_legend_off_the_axes(tmp_path, monkeypatch):
    figures = []
    monkeypatch.setattr("matplotlib.figure.Figure.savefig", lambda fig, path: figures.append(fig))
    store = SimpleNamespace(image=lambda frame: np.zeros((32, 48, 3), np.uint8))
    plot_whatif(store, _fan(), tmp_path / "whatif.png", n=1)
    fig = figures[0]
    bev = fig.axes[1]
    plans = [line for line in bev.lines if len(line.get_xdata()) == 6]  # the ego + 5 waypoints
    assert len(plans) == 5 and all(ax.get_legend() is None for ax in fig.axes)
    forward = sorted((p for p in plans if np.ptp(p.get_xdata()) < 0.5), key=lambda p: p.get_ydata()[-1])
    assert len(forward) == 3 and len({round(float(p.get_xdata()[-1]), 3) for p in forward}) == 3  # not one line
    assert bev.lines.index(forward[0]) > bev.lines.index(forward[2])  # the short plan over the long one
    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    box = fig.legends[0].get_window_extent(renderer)
    assert all(box.y1 <= ax.get_window_extent(renderer).y0 for ax in fig.axes)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["left", "forward", "right"]


def test_whatif_figure_with_standing_queries(tmp_path):
    labels = _fan()
    labels.speeds = np.zeros(5, np.float32)
    store = SimpleNamespace(image=lambda frame: np.zeros((32, 48, 3), np.uint8))
    path = plot_whatif(store, labels, tmp_path / "whatif.png", n=1)
    assert open(path, "rb").read(4) == b"\x89PNG"

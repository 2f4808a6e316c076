"""What a reader sees wrong in a figure, found from matplotlib's own bounding boxes once it is
drawn: a text cut at the figure's edge, two texts on top of each other, a text over another
panel, a legend over the data, a curve leaving its axes without the axes saying so.

:func:`layout_problems` lists them; :func:`cpgtool.figures.style.save_figure` refuses a figure
with any when ``CPGTOOL_FIGURE_CHECK`` is set (the test suite sets it, so every figure a test
or ``reproduce`` writes is checked)."""

from __future__ import annotations

import numpy as np
from matplotlib.legend import Legend
from matplotlib.text import Text

#: pixels a text may reach past the figure's edge, or two boxes may share (antialiasing)
SLACK = 1.0
#: share of a panel's data points a legend may cover
LEGEND_COVER = 0.02
#: an axes that shows its curves capped says so with this attribute (the note it draws)
CAPPED = "_cpgtool_capped_note"


def _drawn_ticks(axis) -> list:
    """The ticks an axis draws: matplotlib's own list where it offers it (a private method),
    else the major and minor ticks whose location is inside the view."""
    update = getattr(axis, "_update_ticks", None)
    if update is not None:
        return list(update())
    low, high = sorted(axis.get_view_interval())
    return [
        t for t in axis.get_major_ticks() + axis.get_minor_ticks() if low <= t.get_loc() <= high
    ]


def _drawn_tick_labels(ax) -> tuple[list[Text], set[int]]:
    """The tick labels of ``ax`` it draws (ticks inside its view), and the ids of all its
    tick label objects (matplotlib keeps labels of ticks outside the view, undrawn)."""
    drawn: list[Text] = []
    every: set[int] = set()
    axes_3d = ax.name == "3d"  # a 3D axis places its tick labels itself: left out
    for axis in (ax.xaxis, ax.yaxis, *((ax.zaxis,) if axes_3d else ())):
        for tick in axis.get_major_ticks() + axis.get_minor_ticks():
            every.update((id(tick.label1), id(tick.label2)))
        if axes_3d:
            continue
        for tick in _drawn_ticks(axis):
            drawn += [t for t in (tick.label1, tick.label2) if t.get_visible()]
        every.add(id(axis.get_offset_text()))
        if axis.get_offset_text().get_visible():
            drawn.append(axis.get_offset_text())
    return drawn, every


def _visible_texts(fig) -> list[Text]:
    ticks, tick_ids = [], set()
    for ax in fig.axes:
        if ax.get_visible() and ax.axison:
            drawn, every = _drawn_tick_labels(ax)
            ticks += drawn
            tick_ids |= every
        else:
            tick_ids |= _drawn_tick_labels(ax)[1]
    out = []
    for text in [*fig.findobj(Text), *ticks]:
        if id(text) in tick_ids and text not in ticks:
            continue
        if not text.get_visible() or not text.get_text().strip():
            continue
        if text.axes is not None and not text.axes.get_visible():
            continue
        if text not in out:
            out.append(text)
    return out


def _overlap(a, b) -> float:
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return max(w, 0.0) * max(h, 0.0)


def _label(text: Text) -> str:
    s = " ".join(text.get_text().split())
    return repr(s if len(s) <= 40 else s[:37] + "...")


def layout_problems(fig) -> list[str]:
    """Every defect :mod:`this module <cpgtool.figures.layout_check>` looks for, in words."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    frame = fig.bbox
    problems: list[str] = []
    legends = [a.get_legend() for a in fig.axes if a.get_legend() is not None]
    legends += list(fig.legends)
    texts = _visible_texts(fig)
    boxes = {id(t): t.get_window_extent(renderer) for t in texts}
    # the legend each text belongs to, if any (a legend lays out its own entries)
    legend_of = {
        id(t): legend for legend in legends for t in (*legend.get_texts(), legend.get_title())
    }
    panels = [a for a in fig.axes if a.get_visible() and a.axison]
    for text in texts:
        box = boxes[id(text)]
        if (
            box.x0 < frame.x0 - SLACK
            or box.y0 < frame.y0 - SLACK
            or box.x1 > frame.x1 + SLACK
            or box.y1 > frame.y1 + SLACK
        ):
            problems.append(f"text {_label(text)} is cut at the figure's edge")
    for i, a in enumerate(texts):
        for b in texts[i + 1 :]:
            if id(a) in legend_of and legend_of[id(a)] is legend_of.get(id(b)):
                continue
            if _overlap(boxes[id(a)], boxes[id(b)]) > SLACK * SLACK * 4:
                problems.append(f"texts {_label(a)} and {_label(b)} overlap")
    for text in texts:
        if id(text) in legend_of:
            continue
        for ax in panels:
            if ax is text.axes:
                continue
            if _overlap(boxes[id(text)], ax.bbox) > SLACK * SLACK * 4:
                problems.append(f"text {_label(text)} lies over another panel")
                break
    for ax in panels:
        legend = ax.get_legend()
        if legend is not None and legend.get_visible():
            problems += _legend_over_data(ax, legend, renderer)
        problems += _curves_off_the_axes(ax)
    return problems


def _data_points(ax) -> np.ndarray:
    """The display coordinates of the finite points of every visible line of ``ax`` inside
    its view."""
    points = []
    for line in ax.get_lines():
        if not line.get_visible() or line.get_label().startswith("_legend_hidden"):
            continue
        xy = np.column_stack([line.get_xdata(orig=False), line.get_ydata(orig=False)]).astype(float)
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if len(xy):
            points.append(line.get_transform().transform(xy))
    if not points:
        return np.zeros((0, 2))
    xy = np.concatenate(points)
    box = ax.bbox
    inside = (
        (xy[:, 0] >= box.x0) & (xy[:, 0] <= box.x1) & (xy[:, 1] >= box.y0) & (xy[:, 1] <= box.y1)
    )
    return xy[inside]


def _legend_over_data(ax, legend: Legend, renderer) -> list[str]:
    xy = _data_points(ax)
    if len(xy) < 20:
        return []
    box = legend.get_window_extent(renderer)
    covered = (xy[:, 0] > box.x0) & (xy[:, 0] < box.x1) & (xy[:, 1] > box.y0) & (xy[:, 1] < box.y1)
    share = float(covered.mean())
    if share > LEGEND_COVER:
        title = ax.get_title() or ax.get_ylabel()
        return [f"the legend of panel {_label(Text(text=title))} covers {share:.0%} of its data"]
    return []


def _curves_off_the_axes(ax) -> list[str]:
    """A line leaving the axes (clipped without a word): a curve whose values leave the
    panel's height where it is inside its width, or any part of an equal-aspect drawing
    leaving the panel; unless its label says "clipped" or the axes carries the note of
    :data:`CAPPED`. Judged in display coordinates (so axhline and axvline, half in axes
    coordinates, are where they are drawn)."""
    if getattr(ax, CAPPED, None):
        return []
    box = ax.bbox
    picture = ax.get_aspect() == 1.0  # an equal-aspect drawing: nothing may leave it
    for line in ax.get_lines():
        if not line.get_visible() or "clipped" in line.get_label():
            continue
        xy = np.column_stack([line.get_xdata(orig=False), line.get_ydata(orig=False)]).astype(float)
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if len(xy) < (2 if picture else 10):
            continue
        with np.errstate(all="ignore"):
            shown = line.get_transform().transform(xy)
        bad = ~np.all(np.isfinite(shown), axis=1)  # e.g. <= 0 on a log axis
        sideways = (shown[:, 0] < box.x0 - SLACK) | (shown[:, 0] > box.x1 + SLACK)
        vertical = (shown[:, 1] < box.y0 - SLACK) | (shown[:, 1] > box.y1 + SLACK)
        off = bad | vertical | (sideways if picture else False)
        if not picture:
            off &= ~sideways  # a time series may run on past a zoomed window
        if off.any():
            label = line.get_label()
            name = label if not label.startswith("_") else "a curve"
            title = _label(Text(text=ax.get_title() or ax.get_ylabel()))
            return [
                f"{name!r} leaves panel {title} ({int(off.sum())} of {len(xy)} points) "
                "without a note"
            ]
    return []

"""The figure layout check (issue 41): :func:`cpgtool.figures.layout_check.layout_problems`
finds each kind of defect a reader sees, on figures drawn here with that defect, and passes
the same figures drawn right. The suite turns it on for every figure written
(``CPGTOOL_FIGURE_CHECK`` in ``conftest.py``), so the figures of ``reproduce`` (run by
``test_house.py``), of every report and closed loop of the tests are held to it."""

from __future__ import annotations

import numpy as np
import pytest

from cpgtool.figures.layout_check import CAPPED, layout_problems
from cpgtool.figures.style import FIGURE_CHECK, new_figure, save_figure, wrapped

T = np.linspace(0.0, 50.0, 2001)


def _two_panels():
    fig, axes = new_figure(2, 1, figsize=(6, 4), sharex=True)
    axes[0].plot(T, np.sin(T), color="k", label="sin")
    axes[1].plot(T, np.cos(T), color="k", label="cos")
    return fig, axes


def test_a_clean_figure_has_no_problem():
    fig, axes = _two_panels()
    axes[0].set_title("top")
    axes[0].legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), frameon=False)
    fig.suptitle("a title that fits", y=0.99)
    fig.tight_layout()
    assert layout_problems(fig) == []


def test_a_title_cut_at_both_edges_is_found_and_wrapping_fits_it():
    title = "change from walk_L80_T1.7 to walk_L50_T2 at 37 s: instantaneous and through a " * 2
    fig, _ = _two_panels()
    fig.suptitle(title)
    fig.tight_layout()
    assert any("cut at the figure's edge" in p for p in layout_problems(fig))
    fig, _ = _two_panels()
    fig.suptitle(wrapped(title, fig, 12))
    fig.tight_layout()
    assert not any("cut" in p for p in layout_problems(fig))


def test_a_panel_title_over_the_panel_above_is_found():
    fig, axes = new_figure(2, 1, figsize=(3, 3))
    axes[0].plot(T, np.sin(T))
    axes[1].plot(T, np.cos(T))
    axes[1].set_title("t = 42.7 s\nwalk_L50_T2\nthree lines tall", fontsize=9)
    fig.subplots_adjust(hspace=0.05)
    assert any("lies over another panel" in p for p in layout_problems(fig))


def test_a_legend_over_the_data_is_found():
    fig, axes = _two_panels()
    axes[1].plot(T, 0.5 * np.ones_like(T), label="a flat line the legend sits on")
    axes[1].legend(loc="center", fontsize=14)
    problems = layout_problems(fig)
    assert any("legend" in p and "covers" in p for p in problems), problems


def test_a_curve_capped_without_a_note_is_found_and_a_note_answers_it():
    fig, axes = _two_panels()
    axes[0].plot(T, 10 * np.exp(-T), label="a start peak")
    axes[0].set_ylim(-1.2, 1.2)
    assert any("leaves panel" in p for p in layout_problems(fig))
    setattr(axes[0], CAPPED, "axis capped at 1.2")
    assert not any("leaves panel" in p for p in layout_problems(fig))


def test_a_log_axis_that_drops_zeros_is_found():
    fig, axes = new_figure(1, 1, figsize=(4, 3))
    y = np.abs(np.sin(T))
    y[::100] = 0.0
    axes.plot(T, y, label="torque ratio")
    axes.set_yscale("log")
    assert any("leaves panel" in p for p in layout_problems(fig))


def test_a_drawing_that_leaves_its_equal_aspect_panel_is_found():
    fig, axes = new_figure(1, 1, figsize=(3, 3))
    axes.plot([0.0, 1.2], [0.0, 0.5], color="tab:red")  # a foot past the panel's edge
    axes.set_xlim(-1.0, 1.0)
    axes.set_ylim(-1.0, 1.0)
    axes.set_aspect("equal")
    assert any("leaves panel" in p for p in layout_problems(fig))


def test_save_figure_refuses_a_defect_when_the_check_is_on(tmp_path, monkeypatch):
    monkeypatch.setenv(FIGURE_CHECK, "1")
    fig, _ = _two_panels()
    fig.suptitle("x" * 400)
    with pytest.raises(AssertionError, match="cut at the figure's edge"):
        save_figure(fig, tmp_path / "bad")
    assert not (tmp_path / "bad.png").exists()

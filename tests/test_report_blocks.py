"""The report's blocks: a figure is drawn only when the report wants figures."""

import matplotlib.pyplot as plt

from orchestrator.report_blocks import Report


def _draw():
    figure, axes = plt.subplots()
    axes.plot([0, 1], [1, 0])
    return figure


def test_a_report_with_figures_saves_each_drawn_figure_and_shows_it(tmp_path):
    (tmp_path / "figures").mkdir()
    report = Report(tmp_path)
    report.figure(_draw, "fig_line", "A line.")
    report.figure(lambda: None, "fig_nothing", "Nothing to show.")
    assert (tmp_path / "figures" / "fig_line.png").stat().st_size > 0
    assert not (tmp_path / "figures" / "fig_nothing.png").exists()
    assert "figures/fig_line.png" in report.markdown() and "fig_nothing" not in report.markdown()


def test_a_report_without_figures_never_draws_them(tmp_path):
    def must_not_draw():
        raise AssertionError("a report without figures drew one")

    report = Report(tmp_path, figures=False)
    report.heading("Numbers only")
    report.figure(must_not_draw, "fig_costly", "Costly to draw.")
    assert report.markdown() == "## Numbers only\n"

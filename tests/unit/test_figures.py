"""The report's figures, drawn from a short offline run: what they mark, by the
text of their SVG."""
from __future__ import annotations

from sling_ros.cli.figures import _events, plot_mission
from sling_ros.core.simulate import simulate
from tests.conftest import mission

EVENTS = [{"t_s": None, "event": "mode run: start-up"},
          {"t_s": 0.5, "event": "measured phase deployment"},
          {"t_s": 1.0, "event": "mode hold: operator hold"},
          {"t_s": 2.0, "event": "mode run: operator resume"},
          {"t_s": 3.0, "event": "trip: filtered tension 3 N >= tension_trip 2.9 N"},
          {"t_s": 3.5, "event": "watchdog: the simulator held the sling"},
          {"t_s": 4.0, "event": "reset (trip was: filtered tension)"},
          {"t_s": 9.0, "event": "mission degraded"}]


def test_holds_resumes_trips_watchdogs_and_the_end_are_marked_phases_are_not():
    marks = _events(EVENTS)
    assert [(t, label) for t, label, _ in marks] == [
        (1.0, "mode hold"), (2.0, "mode run"), (3.0, "trip"), (3.5, "watchdog"),
        (4.0, "reset (trip was"), (9.0, "mission degraded")]
    colours = {label: colour for _, label, colour in marks}
    assert colours["trip"] == colours["watchdog"] != colours["mode hold"]


def test_the_figure_draws_the_marks_limits_and_prediction_apart(tmp_path):
    run = simulate(mission("lab_ideal"))
    written = plot_mission(run.series, run.summary["phases"], [tmp_path / "m.svg",
                                                              tmp_path / "m.png"],
                           "Scenario B, lockstep", reference=run.series, events=EVENTS,
                           tension_limits={"tension trip": 3.3}, nominal={"tension": 1.98})
    assert [p.name for p in written] == ["m.svg", "m.png"] and all(p.stat().st_size for p in written)
    svg = written[0].read_text()
    for words in ("mode hold", "trip", "watchdog", "mission degraded", "offline prediction",
                  "run − pred.", "tension trip", "nominal", "Scenario B, lockstep"):
        assert words in svg, words
    assert "measured phase" not in svg

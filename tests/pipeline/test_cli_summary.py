"""The line `sketch2motion animate` ends with: what plays, not only the prompt's class."""

from __future__ import annotations

from pipeline.cli.animate import summary_line

REPORT = {"morphology": "biped", "morphology_confidence": 1.0, "action": "wave", "confidence": 0.8,
          "frames": 48, "fps": 24}


def test_the_summary_names_what_plays_when_the_class_names_another_verb():
    # "he lifts his right knee high and hops on his left leg": the whole prompt's class is wave
    # ("lifts"), while the program plays a kick of the right leg, then a hop.
    text = "kick (right leg) strongly (0.7 s), then hop (left leg) forward (1.3 s)"
    line = summary_line({**REPORT, "interpretation": {"text": text, "main_verb": "kick"}})
    assert line == f"biped (1.00) · {text} (0.80) · 48 frames at 24 fps"


def test_without_an_interpretation_the_summary_names_the_class():
    assert summary_line(REPORT) == "biped (1.00) · wave (0.80) · 48 frames at 24 fps"
    assert summary_line({**REPORT, "interpretation": {"text": ""}}).startswith("biped (1.00) · wave (0.80)")

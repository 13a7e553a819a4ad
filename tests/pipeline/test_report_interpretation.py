"""The report's interpretation carries the program's main verb beside the single-action class."""

from __future__ import annotations

from pipeline.motion.program import parse_program
from pipeline.report import interpretation


def test_the_report_names_the_programs_verb_when_the_class_differs():
    program = parse_program("the kid sits down slowly", use_model=False)
    info = {"interpretation": "sit slowly", "program": program.to_dict()}
    read = interpretation(info)
    assert read["main_verb"] == "sit"
    assert read["text"] == "sit slowly" and read["unused_words"] == program.unused


def test_an_old_report_without_a_program_still_reads():
    assert interpretation({}) == {"text": "", "main_verb": "", "unused_words": [], "negated": []}

"""One verdict enum (model.verdict) for the analysis, the station, the log, the ticket, the CLI and the console."""

from __future__ import annotations

import json

import pytest

from model.analysis import verdict_for
from model.verdict import Verdict
from station.cli.inspect import EXIT_ABORTED, EXIT_NOT_ASSESSED, EXIT_VERDICT, exit_status
from station.log.models import Outcome
from tui.review import FilterError, parse_verdict


def test_the_values_are_the_log_and_json_contract() -> None:
    assert [v.value for v in Verdict] == ["PASS", "FAIL", "REFER", "NOT_ASSESSED", "ABORTED"]
    assert Outcome is Verdict  # the log's outcome is the same enum
    assert json.dumps({"verdict": Verdict.NOT_ASSESSED}) == '{"verdict": "NOT_ASSESSED"}'
    assert Verdict.NOT_ASSESSED.words == "NOT ASSESSED"
    assert [v for v in Verdict if v.decided] == [Verdict.PASS, Verdict.FAIL, Verdict.REFER]


@pytest.mark.parametrize("text", ["NOT_ASSESSED", "not assessed", " Not_Assessed ", Verdict.NOT_ASSESSED])
def test_parse_takes_any_case_and_a_space(text: object) -> None:
    assert Verdict.parse(text) is Verdict.NOT_ASSESSED


def test_parse_refuses_what_names_no_verdict_and_says_what_to_use() -> None:
    for bad in ("OK", "", None, "pass-double"):
        with pytest.raises(ValueError, match="use one of PASS, FAIL, REFER, NOT_ASSESSED, ABORTED"):
            Verdict.parse(bad)


def test_the_analysis_gives_enum_members() -> None:
    assert verdict_for((0.40, 0.45), 0.35) is Verdict.PASS
    assert verdict_for((0.30, 0.34), 0.35) is Verdict.FAIL
    assert verdict_for((0.30, 0.40), 0.35) is Verdict.REFER


def test_cli_exit_status_and_console_filter_read_the_same_enum() -> None:
    assert [exit_status(v) for v in Verdict] == [EXIT_VERDICT] * 3 + [EXIT_NOT_ASSESSED, EXIT_ABORTED]
    assert exit_status(None) == EXIT_ABORTED and exit_status("not assessed") == EXIT_NOT_ASSESSED
    assert parse_verdict("not assessed") == "NOT_ASSESSED" and parse_verdict("  ") is None
    with pytest.raises(FilterError, match="use one of PASS"):
        parse_verdict("MAYBE")

import json
from pathlib import Path

import numpy as np
import pytest

from clasp_cli.data.actions import check_range, parse_actions
from clasp_cli.errors import ClaspError


def test_inline_json_and_csv_actions_parse_to_the_same_numbers(tmp_path: Path) -> None:
    want = [12.0, 30.0, 5.5]
    assert parse_actions("12, 30,5.5").tolist() == want
    (tmp_path / "a.json").write_text(json.dumps(want))
    (tmp_path / "b.json").write_text(json.dumps({"actions": want}))
    (tmp_path / "c.csv").write_text("action\n12\n30\n5.5\n")
    (tmp_path / "d.csv").write_text("12,30\n5.5\n")
    for name in ("a.json", "b.json", "c.csv", "d.csv"):
        assert parse_actions(str(tmp_path / name)).tolist() == want, name


@pytest.mark.parametrize("spec, message", [("", "empty"), ("1,x", "not a number"), ("1,nan", "nan")])
def test_bad_inline_actions_are_refused(spec: str, message: str) -> None:
    with pytest.raises(ClaspError, match=message):
        parse_actions(spec)


def test_bad_action_files_are_refused(tmp_path: Path) -> None:
    (tmp_path / "empty.json").write_text("[]")
    (tmp_path / "obj.json").write_text('{"u": [1]}')
    (tmp_path / "broken.json").write_text("[1,")
    with pytest.raises(ClaspError, match="no actions"):
        parse_actions(str(tmp_path / "empty.json"))
    with pytest.raises(ClaspError, match="list of numbers"):
        parse_actions(str(tmp_path / "obj.json"))
    with pytest.raises(ClaspError, match="not valid JSON"):
        parse_actions(str(tmp_path / "broken.json"))
    with pytest.raises(ClaspError, match="not found"):
        parse_actions(str(tmp_path / "missing.csv"))


def test_actions_outside_the_trained_range_are_refused() -> None:
    check_range(np.array([0.0, 40.0]), 0.0, 40.0)
    with pytest.raises(ClaspError, match=r"action 2 \(41°\) is outside the trained range \[0, 40\]°"):
        check_range(np.array([3.0, 41.0, -2.0]), 0.0, 40.0)

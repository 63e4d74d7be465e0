"""Every reader of a user's JSON file (plans for the validator and for the simulator, letters) names the file,
and the line and column where the text is not JSON, with its own error class."""

import pytest

from gtpmip.robots.warehouse.letter import LetterFormatError, load_letter
from gtpmip.robots.warehouse.plan import PlanFormatError as SimPlanFormatError
from gtpmip.robots.warehouse.plan import load_plan_dict
from gtpmip.solve.plan.plan import PlanFormatError, read_plan_file

READERS = [(read_plan_file, PlanFormatError, "plan"), (load_plan_dict, SimPlanFormatError, "plan"),
           (load_letter, LetterFormatError, "letter")]


@pytest.mark.parametrize("read, error, what", READERS)
def test_a_file_that_is_not_json_is_named_at_its_line_and_column(read, error, what, tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{\n  "steps": [1, 2,,]\n}')
    with pytest.raises(error, match=rf"^{path}:2:18: the {what} is not JSON: Expecting value$"):
        read(path)


@pytest.mark.parametrize("read, error, what", READERS)
def test_a_missing_file_and_one_that_is_not_utf8_are_named(read, error, what, tmp_path):
    with pytest.raises(error, match=rf"^{tmp_path / 'missing.json'}: cannot read the {what}: No such file"):
        read(tmp_path / "missing.json")
    path = tmp_path / "latin1.json"
    path.write_bytes(b'{"name": "caf\xe9"}')
    with pytest.raises(error, match=rf"^{path}: the {what} is not JSON: not UTF-8 text \(invalid continuation byte\)"):
        read(path)


@pytest.mark.parametrize("read, error", [(read_plan_file, PlanFormatError), (load_plan_dict, SimPlanFormatError)])
def test_a_plan_file_must_hold_an_object(read, error, tmp_path):
    path = tmp_path / "list.json"
    path.write_text("[1, 2]")
    with pytest.raises(error, match=rf"^{path}: the plan JSON is a list, not an object$"):
        read(path)

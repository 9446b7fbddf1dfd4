"""studies.common.explain: every candidate fitted to one figure, the best by reproduced thesis numbers."""

import math

import pydantic
import pytest

from hybriddesign.studies import common


class Toy(pydantic.BaseModel):
    a_s: float = 1.0
    b_s: float = 1.0


def toy_figures(hardware, o):
    """``drop`` depends on both; ``time`` only on ``a_s``: fitting ``b_s`` leaves ``time`` at 1."""
    return {"drop": 1.0 / (o.a_s * o.b_s), "time": o.a_s}


THESIS = {"drop": (0.5, 0.05), "time": (2.0, 0.05)}


def test_the_candidate_reproducing_most_wins_and_physical_values_come_first():
    a = common.Candidate("options", "a_s", "a", (0.0, 10.0), "toy")
    b = common.Candidate("options", "b_s", "b", (0.0, 10.0), "toy")
    table, best = common.explain([b, a], {}, Toy(), toy_figures, "drop", THESIS)
    assert best["name"] == "options.a_s" and best["reproduced"] == 2
    assert best["value"] == pytest.approx(2.0, rel=2e-3)
    assert list(table.reproduced) == [1, 2]
    unphysical_a = common.Candidate("options", "a_s", "a", (0.0, 1.5), "toy")
    _, best = common.explain([b, unphysical_a], {}, Toy(), toy_figures, "drop", THESIS)
    assert best["name"] == "options.b_s"  # 1 physical beats 2 unphysical
    m = common.best_metrics(best, ("drop", "time"), THESIS)
    assert m["best_reproduced"] == 1 and m["thesis_numbers"] == 2 and m["best_time"] == 1.0


def test_a_candidate_that_cannot_reach_the_target_is_a_row_not_a_crash():
    a = common.Candidate("options", "a_s", "a", (0.0, 10.0), "toy", bracket=(0.9, 1.1))
    table, best = common.explain([a], {}, Toy(), toy_figures, "drop", THESIS)
    assert best == {} and "not reached" in table.error[0] and table.reproduced[0] == 0
    assert common.best_metrics(best, ("drop",), THESIS) == {"thesis_numbers": 2}
    assert common.reproduced({"drop": math.nan, "time": 2.05}, THESIS) == 1

"""Excursions of the skin total over 1.1x the limit: where they start, peak and end, and who rose."""
import numpy as np

from hybrid_ctrl.excursions import force_excursions

PARTS = ("index", "middle", "ring", "thumb", "palm")


def _forces(rows):
    return np.array(rows, dtype=float)


def test_an_excursion_reports_its_onset_peak_length_riser_and_new_contact():
    # limit 10 N: totals 9, 9, 13 (palm appears), 14, 10.5, 12, 12 (ends with the run)
    f = _forces([[4, 5, 0, 0, 0], [4, 5, 0, 0, 0], [4, 5, 0, 0, 4], [4, 6, 0, 0, 4],
                 [3, 4, 0, 0, 3.5], [4, 5, 0, 3, 0], [4, 5, 0, 3, 0]])
    out = force_excursions(f, 10.0, PARTS, np.arange(7) * 0.01)
    assert len(out) == 2
    first, second = out
    assert first["onset_time"] == 0.02 and first["before"] == 0.9 and first["onset"] == 1.3
    assert first["peak"] == 1.4 and first["steps_to_peak"] == 1 and first["steps_over"] == 2
    assert first["largest_riser"] == "palm" and first["new_contact"] == ["palm"]
    # 10.5 N is under 1.1 x 10: the second excursion starts after it, with the thumb new
    assert second["before"] == 1.05 and second["steps_over"] == 2 and second["new_contact"] == ["thumb"]


def test_no_excursion_under_the_threshold_and_one_at_the_first_step_has_no_step_before():
    quiet = _forces([[1, 1, 0, 0, 0]] * 5)
    assert force_excursions(quiet, 10.0, PARTS, np.arange(5)) == []
    start = force_excursions(_forces([[12, 0, 0, 0, 0], [1, 0, 0, 0, 0]]), 10.0, PARTS, np.arange(2))
    assert start == [{"onset_time": 0.0, "before": None, "onset": 1.2, "peak": 1.2, "steps_to_peak": 0,
                      "steps_over": 1, "largest_riser": None, "new_contact": []}]
    assert force_excursions(quiet, 0.0, PARTS, np.arange(5)) == []  # no limit: nothing to exceed

"""The episode summary's force figures: the hardest-pressed taxel and the palm's part of the peak."""
import numpy as np

from hybrid_ctrl.episode import FINGER_FORCE_ORDER, run_episode
from hybrid_ctrl.scenario import load_scenario


def test_the_summary_reports_the_peak_taxel_and_the_palms_share_of_the_peak_total():
    s = load_scenario()
    s.recording = False
    s.station.object = "sponge"
    s.duration = 3.2  # the pinch touches the sponge by 3 s
    summary = run_episode(s, trial=0, record=True)
    trajectory = summary["trajectory"]
    normals = trajectory["tactile"][:, 2::3]  # (T, N) taxel normals at the control steps
    assert summary["peak_taxel_normal_force"] == np.max(normals) > 0.05
    assert summary["peak_taxel_normal_force"] < summary["peak_total_normal_force"]
    forces = trajectory["finger_force"]  # (T, 5) index, middle, ring, thumb, palm
    k = int(np.argmax(forces.sum(1)))
    palm = forces[k, FINGER_FORCE_ORDER.index("palm")]
    assert 0.0 <= summary["palm_share_at_peak"] <= 1.0
    np.testing.assert_allclose(summary["palm_share_at_peak"], palm / forces[k].sum(), rtol=1e-9)
    # what the skin could not see: present, consistent, on a skinned body when nonzero
    assert 0.0 <= summary["unsensed_force_at_peak"] <= summary["peak_unsensed_force"]
    assert summary["unsensed_body_at_peak"] is None or summary["unsensed_body_at_peak"] in _skinned_bodies()
    unsensed = trajectory["unsensed_force"]  # (T, B) per skinned body, the same samples
    assert unsensed.shape == (len(trajectory["time"]), len(_skinned_bodies())) and np.all(unsensed >= 0)
    np.testing.assert_allclose(summary["peak_unsensed_force"], unsensed.sum(1).max(), rtol=1e-12)
    np.testing.assert_allclose(summary["peak_all_contact_force"], (forces.sum(1) + unsensed.sum(1)).max(), rtol=1e-9)
    assert summary["peak_all_contact_force"] >= summary["peak_total_normal_force"]
    from hybrid_ctrl.excursions import force_excursions  # the summary's excursions are the trajectory's
    assert summary["safety_excursions"] == force_excursions(forces, summary["safety_total_limit"], FINGER_FORCE_ORDER,
                                                            trajectory["time"])


def _skinned_bodies():
    from plant.skin_layout import load_layout

    return load_layout("paper-384").body_names


def test_the_unsensed_summary_takes_magnitudes_per_body_at_the_peak_tick():
    from hybrid_ctrl.summary import unsensed_summary as _unsensed_summary

    bodies = ["link_3_tip", "link_15_tip"]
    unsensed = np.zeros((6, 4))  # 2 bodies x 3 axes, 4 ticks
    unsensed[0:3, 1] = (3.0, 4.0, 0.0)  # 5 N on the index tip at tick 1
    unsensed[3:6, 2] = (0.0, 0.0, 2.0)  # 2 N on the thumb tip at tick 2
    unsensed[0:3, 2] = (1.0, 0.0, 0.0)
    out = _unsensed_summary(unsensed, bodies, normal_total=np.array([0.0, 1.0, 4.0, 2.0]))
    # all contact, tick by tick: skin 0, 1, 4, 2 plus unsensed 0, 5, 3, 0 -> largest 7 at tick 2
    assert out == {"peak_unsensed_force": 5.0, "unsensed_force_at_peak": 3.0, "unsensed_body_at_peak": "link_15_tip",
                   "peak_all_contact_force": 7.0}
    assert _unsensed_summary(None, bodies, np.zeros(4))["peak_unsensed_force"] is None
    quiet = _unsensed_summary(np.zeros((6, 4)), bodies, np.ones(4))
    assert quiet["unsensed_body_at_peak"] is None and quiet["peak_unsensed_force"] == 0.0

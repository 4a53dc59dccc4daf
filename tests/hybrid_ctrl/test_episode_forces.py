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

"""Moving-obstacle predictions (planner/obstacles.py): the covariance cap and the mean stop."""

import numpy as np
import pytest

from planner.obstacles import ConstantVelocityObstacle


def _drifting(**kw) -> ConstantVelocityObstacle:
    """An obstacle at the origin whose estimated velocity (0.3, -0.2) m/s is noise."""
    return ConstantVelocityObstacle(
        state=[0.0, 0.0, 0.3, -0.2], state_cov=np.diag([9.0, 9.0, 0.25, 0.25]), t0_s=-1.0,
        accel_psd=0.05, manoeuvre_sigma_mps=3.0, manoeuvre_tau_s=10.0, **kw,
    )  # fmt: skip


def test_a_stopped_mean_stays_where_it_is_at_the_stop_and_drifts_before_it():
    times = np.array([0.0, 7.5, 15.0, 40.0, 90.0])
    drift_m, drift_c = _drifting(cov_cap_s=15.0).predict(times)
    stop_m, stop_c = _drifting(cov_cap_s=15.0, mean_stop_s=15.0).predict(times)
    np.testing.assert_allclose(stop_m[:3], drift_m[:3])  # the committed horizon is unchanged
    np.testing.assert_allclose(stop_c, drift_c)  # so is every covariance
    np.testing.assert_allclose(stop_m[3:], np.broadcast_to(stop_m[2], (2, 2)))
    np.testing.assert_allclose(drift_m[4], [0.3 * 91.0, -0.2 * 91.0])  # 27 m off without it


def test_the_stop_moves_with_the_planner_clock():
    shifted = _drifting(cov_cap_s=15.0, mean_stop_s=20.0).shifted(5.0)
    assert (shifted.cov_cap_s, shifted.mean_stop_s, shifted.t0_s) == (10.0, 15.0, -6.0)
    later = _drifting(cov_cap_s=15.0, mean_stop_s=20.0).predict(np.array([25.0, 60.0]))[0]
    np.testing.assert_allclose(shifted.predict(np.array([20.0, 55.0]))[0], later)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"mean_stop_s": 15.0}, "mean_stop_s must be None or finite and at least cov_cap_s"),
        ({"cov_cap_s": 15.0, "mean_stop_s": 10.0}, "at least cov_cap_s (15.0), got 10.0"),
        ({"cov_cap_s": 15.0, "mean_stop_s": np.nan}, "mean_stop_s must be None or finite"),
    ],
)
def test_a_stop_before_the_cap_or_without_one_is_refused(kw, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        _drifting(**kw)

"""Fence parameters (companion/airspace.py) and the parameter encodings (mavlink/params.py)."""

import numpy as np
import pytest

from companion.airspace import Airspace, fence_from_params, home_circle
from companion.mavlink.link import mavlink
from companion.mavlink.params import decode_value, encode_value


def test_ardupilot_limits_count_only_when_the_fence_is_enabled_and_typed():
    values = {"FENCE_ENABLE": 1.0, "FENCE_TYPE": 7.0, "FENCE_ALT_MAX": 100.0,
              "FENCE_RADIUS": 150.0, "FENCE_MARGIN": 2.0}  # fmt: skip
    p = fence_from_params("ardupilot", values)
    assert (p.alt_max_rel_m, p.home_radius_m, p.margin_m) == (100.0, 150.0, 2.0)
    (circle,) = home_circle(p)
    assert circle.kind == "inclusion" and circle.radius_m == 150.0
    assert np.allclose(circle.center, 0.0)
    polygons_only = fence_from_params("ardupilot", {**values, "FENCE_TYPE": 4.0})
    assert polygons_only.alt_max_rel_m is None and home_circle(polygons_only) == ()
    off = fence_from_params("ardupilot", {**values, "FENCE_ENABLE": 0.0})
    assert off.alt_max_rel_m is None and off.home_radius_m is None
    at_arming = fence_from_params("ardupilot", {**values, "FENCE_ENABLE": 0.0,
                                                "FENCE_AUTOENABLE": 1.0})  # fmt: skip
    assert at_arming.alt_max_rel_m == 100.0  # on once armed: kept from the start


def test_px4_limits_are_on_when_positive():
    p = fence_from_params("px4", {"GF_MAX_VER_DIST": 80.0, "GF_MAX_HOR_DIST": 0.0})
    assert p.alt_max_rel_m == 80.0 and p.home_radius_m is None
    assert fence_from_params("px4", {}).alt_max_rel_m is None


def test_route_altitude_is_held_below_the_maximum_with_the_check_margin():
    air = Airspace(margin_m=10.0, alt_max_rel_m=100.0, alt_source="FENCE_ALT_MAX")
    assert air.altitude_violation(95.0) is None  # check margin 5 m
    why = air.altitude_violation(96.0)
    assert "100 m" in why and "FENCE_ALT_MAX" in why and "5 m margin" in why
    assert Airspace().altitude_violation(5000.0) is None


@pytest.mark.parametrize(
    "value, ptype, bytewise, field",
    [
        # PX4 (bytewise, measured): GF_ACTION 2 arrives as the float whose bits are int 2.
        (2, mavlink.MAV_PARAM_TYPE_INT32, True, 2.802596928649634e-45),
        # Sent as a cast to PX4, 3.0 would be the int 1077936128 (measured): not what is sent.
        (3, mavlink.MAV_PARAM_TYPE_INT32, True, 4.203895392974451e-45),
        (7, mavlink.MAV_PARAM_TYPE_INT8, False, 7.0),  # ArduPilot: a cast
        (100.0, mavlink.MAV_PARAM_TYPE_REAL32, True, 100.0),  # floats are floats everywhere
    ],
)
def test_integer_parameters_are_encoded_as_each_autopilot_does(value, ptype, bytewise, field):
    assert encode_value(value, ptype, bytewise) == pytest.approx(field, rel=1e-6, abs=0)
    assert decode_value(field, ptype, bytewise) == value

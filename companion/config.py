"""The companion's configuration: one ``CompanionConfig`` composed of typed sections.

Each section is a dataclass whose fields carry their units in the name (``_m``, ``_s``, ``_hz``,
``_mps``, ``_m2ps3``; ``unit=`` where the name cannot) and declare, beside the default, what a
value must satisfy (``setting(10.0, gt=0)``: a bound on each side, or the choices of a string).
A rule that ties fields together has one owner: the dataclass holding the fields, in its
``cross_field_errors`` (a ``Manoeuvre``'s hover sigma at most its sigma; the planning risk
bound below its risk model's alpha limit, ``planner.chance.RiskModel``). ``validate`` walks the
sections (nested dataclasses, the per-kind tables, lists, unset optional keys skipped) and
raises ConfigError naming the first key whose value breaks a declaration.

``load_config`` reads a TOML file whose tables are the sections (``[link]``, ``[intake]``,
``[tracking]``, ...) and refuses unknown keys, naming them. A new key is one declared field; a
new section one more dataclass and one more field of ``CompanionConfig``; neither the loader
nor the checker needs a change.

TOML example::

    [link]
    connect = "udpin:0.0.0.0:14550"
    signing_key_file = "/etc/ccrrt/signing.key"

    [intake]
    reference = "home"
    [intake.adsb_noise.14]          # emitter type 14 (UAV)
    pos_sigma_m = 8.0

    [tracking]
    accel_psd_m2ps3 = 0.5
    max_tracks = 256
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Callable, Iterable, Iterator
from dataclasses import MISSING, dataclass, field
from pathlib import Path
from typing import Any

from planner.chance import RISK_MODELS, RiskModel, risk_model_named


@dataclass(frozen=True)
class Spec:
    """What a configuration value must satisfy: bounds (None: none on that side) for a number,
    or the allowed strings; for a table or a list, each of its values. A number must also be
    finite. ``unit`` is the value's unit when the key's name does not carry it."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] | None = None
    unit: str | None = None

    def problem(self, value: Any) -> str | None:
        """What is wrong with ``value`` ("must be > 0, got -1.0"), or None."""
        if self.choices is not None:
            if value in self.choices:
                return None
            return f"must be one of {', '.join(self.choices)}, got {value!r}"
        if isinstance(value, float) and not math.isfinite(value):
            return f"must be finite, got {value!r}"
        if (
            (self.gt is None or value > self.gt)
            and (self.ge is None or value >= self.ge)
            and (self.lt is None or value < self.lt)
            and (self.le is None or value <= self.le)
        ):
            return None
        return f"must be {self.describe()}, got {value}"

    def describe(self) -> str:
        """The bounds as the error messages state them: "> 0", "in [0, 1)", ..."""
        lo, hi = _first(self.gt, self.ge), _first(self.lt, self.le)
        if hi is None:
            return f"{'>' if self.gt is not None else '>='} {_num(lo)}"
        if lo is None:
            return f"{'<' if self.lt is not None else '<='} {_num(hi)}"
        left, right = "(" if self.gt is not None else "[", ")" if self.lt is not None else "]"
        return f"in {left}{_num(lo)}, {_num(hi)}{right}"

    @property
    def bounded(self) -> bool:
        """Some bound or choice is declared."""
        return self.choices is not None or any(
            b is not None for b in (self.gt, self.ge, self.lt, self.le)
        )


def _first(*values: float | None) -> float | None:
    return next((v for v in values if v is not None), None)


def _num(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def setting(
    default: Any = MISSING,
    *,
    factory: Callable[[], Any] | None = None,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: Iterable[str] | None = None,
    unit: str | None = None,
) -> Any:
    """A configuration field: its default (or ``factory`` for a table or a list) and what its
    value must satisfy (``Spec``), checked by ``validate``."""
    spec = Spec(gt, ge, lt, le, None if choices is None else tuple(choices), unit)
    made = MISSING if factory is None else factory
    return field(default=default, default_factory=made, metadata={"spec": spec})


def spec_of(f: dataclasses.Field) -> Spec | None:
    """The ``Spec`` a field declares with ``setting``, or None."""
    return f.metadata.get("spec")


def _default_streams() -> dict[str, float]:
    # Rates (Hz) asked of the autopilot with SET_MESSAGE_INTERVAL. ArduPilot sends nothing on a new
    # link until asked, ADSB_VEHICLE (id 246) included (shared/notes/mavlink-facts.md).
    return {
        "GLOBAL_POSITION_INT": 10.0,
        "SYSTEM_TIME": 1.0,
        "HOME_POSITION": 0.5,
        "MISSION_CURRENT": 2.0,
        "EXTENDED_SYS_STATE": 2.0,
        "ADSB_VEHICLE": 10.0,
        "UTM_GLOBAL_POSITION": 5.0,
        # Off (rate 0): what PX4 streams on an onboard link by default at up to 250 Hz, which
        # the companion does not use (over 1200 messages/s at 5x sim speed, measured).
        **dict.fromkeys(
            [
                "HIGHRES_IMU",
                "ATTITUDE",
                "ATTITUDE_QUATERNION",
                "ATTITUDE_TARGET",
                "LOCAL_POSITION_NED",
                "ODOMETRY",
                "POSITION_TARGET_LOCAL_NED",
                "SERVO_OUTPUT_RAW",
                "VFR_HUD",
                "ALTITUDE",
                "DISTANCE_SENSOR",
                "GPS_RAW_INT",
                "TIMESYNC",
            ],
            0.0,
        ),  # fmt: skip
    }


@dataclass
class LinkConfig:
    """The MAVLink connection (companion/link.py)."""

    connect: str = "udpin:0.0.0.0:14550"
    """Connection string as MAVProxy users type it: udpin:/udpout:/tcp:/tcpin:HOST:PORT or
    DEVICE[,BAUD] for a serial port."""
    baud: int = setting(57600, gt=0, unit="bit/s")
    """Serial baud rate when the connection string names none."""
    sysid: int | None = setting(None, ge=1, le=255)
    """Own system id; None adopts the autopilot's (an onboard computer shares its vehicle's id)."""
    compid: int = setting(191, ge=1, le=255)
    """Own component id: MAV_COMP_ID_ONBOARD_COMPUTER."""
    target_system: int | None = setting(None, ge=1, le=255)
    """Autopilot system id to accept; None takes the first autopilot heartbeat seen."""
    heartbeat_hz: float = setting(1.0, gt=0)
    silence_s: float = setting(3.0, gt=0)
    """Wall seconds without an autopilot heartbeat after which the autopilot counts as lost."""
    signing_key_file: str | None = None
    """MAVLink 2 signing key file: 64 hex digits, 32 raw bytes, or a passphrase (SHA-256)."""
    signing_link_id: int = setting(0, ge=0, le=255)
    streams_hz: dict[str, float] = setting(factory=_default_streams, ge=0)
    """Message name -> rate in Hz requested with SET_MESSAGE_INTERVAL on (re)discovery."""
    stream_rerequest_s: float = setting(2.0, gt=0)
    """Timebase seconds after which a requested stream not yet seen is requested again; the
    pause doubles with each try (at most 30 s), ``stream_tries`` tries in all."""
    stream_tries: int = setting(8, gt=0)


@dataclass
class EmitterNoise:
    """1-sigma report noise of one kind of traffic source (ENU metres, m/s)."""

    pos_sigma_m: float = setting(15.0, gt=0)
    alt_sigma_m: float = setting(15.0, gt=0)
    vel_sigma_mps: float = setting(2.0, gt=0)


def _default_adsb_noise() -> dict[str, EmitterNoise]:
    # Keys: "default" or an ADSB_EMITTER_TYPE number as a string. ADS-B carries no accuracy fields
    # (no NACp/NIC), so these stand in for them.
    return {
        "default": EmitterNoise(15.0, 15.0, 2.0),
        "14": EmitterNoise(10.0, 10.0, 1.0),  # UAV
        "7": EmitterNoise(10.0, 10.0, 1.0),  # rotorcraft
    }


@dataclass
class IntakeConfig:
    """Traffic intake: validation limits and measurement noise (companion/intake.py)."""

    reference: str = "first_fix"
    """ENU origin: "first_fix" (the ownship's first GLOBAL_POSITION_INT), "home" (HOME_POSITION)
    or "LAT,LON,ALT" (degrees, metres AMSL)."""
    accept_simulated: bool = True
    """Accept ADS-B reports flagged ADSB_FLAGS_SIMULATED (ArduPilot's SIM_ADSB sets it)."""
    max_speed_mps: float = setting(350.0, gt=0)
    max_vspeed_mps: float = setting(60.0, gt=0)
    min_alt_m: float = setting(-500.0, ge=-1000.0)
    max_alt_m: float = setting(20000.0, gt=0)
    """Reports whose altitude (m, AMSL or pressure altitude as reported) lies outside
    [min_alt_m, max_alt_m] are dropped as implausible; no ground lies below -1000 m (the Dead
    Sea shore is at -430 m)."""
    max_tslc_s: float = setting(10.0, ge=0)
    """ADS-B reports whose time since last communication exceeds this are dropped as stale."""
    tslc_fresh_s: float = setting(1.0, ge=0)
    """tslc of a fresh report (ArduPilot reports 1 s for data just heard). A report with a larger
    tslc is dated age = tslc - tslc_fresh_s before its receipt."""
    tslc_growth_mps: float = setting(5.0, ge=0)
    """Position sigma of a stale report grows as sqrt(sigma^2 + (tslc_growth_mps * age)^2): the
    age is known to whole seconds only."""
    min_report_interval_s: float = setting(0.05, ge=0)
    """Reports of one id closer together than this (vehicle seconds) are dropped as a flood."""
    duplicate_window_s: float = setting(2.0, ge=0)
    """An identical repeat of an id's last report within this time (or with a larger tslc) is a
    duplicate, not a new measurement."""
    ownship_icao: int | None = setting(None, ge=1, le=0xFFFFFF)
    """The ownship's own ICAO address: ADS-B reports of it are echoes, never traffic."""
    echo_radius_m: float = setting(30.0, ge=0)
    echo_alt_m: float = setting(20.0, ge=0)
    echo_speed_mps: float = setting(5.0, ge=0)
    """An ADS-B report this close to the ownship in position, altitude and velocity is its echo,
    unless its address was heard beyond twice these bounds before (intake module docstring)."""
    pressure_alt_extra_sigma_m: float = setting(20.0, ge=0)
    """Added (in quadrature) to the altitude sigma when ADS-B altitude_type is pressure (QNH)."""
    adsb_noise: dict[str, EmitterNoise] = field(default_factory=_default_adsb_noise)
    mavlink_noise: EmitterNoise = field(default_factory=lambda: EmitterNoise(3.0, 5.0, 0.5))
    """Noise of GLOBAL_POSITION_INT from other MAVLink vehicles (it has no accuracy fields)."""
    utm_min_sigma_m: float = setting(1.0, gt=0)
    """Floor on UTM_GLOBAL_POSITION h_acc/v_acc; a zero (unknown) accuracy uses mavlink_noise."""
    min_list_radius_m: float = setting(10000.0, ge=0)
    """ArduPilot forwards no ADS-B traffic beyond its ADSB_LIST_RADIUS (2 km by default on
    Copter): the companion reads it at start and warns when it is below this (m)."""
    adsb_time_sigma_s: float = setting(1.0, ge=0)
    """Std (s) of an ADS-B report's time as its position's time. A receiver stamps reports when
    it hears them, but a ground network or UTM service resends state vectors whose row time is
    not the position's (1-2 s off, README "Tracking traffic"); the tracker moves the position
    along the velocity by this much (``Measurement.time_sigma_s``)."""
    utm_time_sigma_s: float = setting(0.1, ge=0)
    """The same for UTM_GLOBAL_POSITION with its own time (TIME_VALID); without it, the ADS-B
    value."""

    def noise_for_emitter(self, emitter_type: int) -> EmitterNoise:
        """The configured ADS-B noise for an emitter type, or the default."""
        return self.adsb_noise.get(str(emitter_type), self.adsb_noise["default"])

    def cross_field_errors(self) -> Iterator[tuple[str, str]]:
        """(key, what is wrong) for each broken rule between the intake's fields."""
        if "default" not in self.adsb_noise:
            yield "adsb_noise", "needs a 'default' entry"
        if not self.min_alt_m < self.max_alt_m:
            yield "min_alt_m", f"must be below max_alt_m ({self.max_alt_m}), got {self.min_alt_m}"


@dataclass
class Manoeuvre:
    """How much a kind of traffic may change its velocity, for predictions (planner/obstacles.py,
    ``manoeuvre_variance``): an Ornstein-Uhlenbeck velocity deviation of stationary std
    ``sigma_mps`` (m/s) and time constant ``tau_s`` (s) about the estimated velocity."""

    sigma_mps: float = setting(4.0, ge=0)
    tau_s: float = setting(10.0, ge=0)
    hover_sigma_mps: float | None = setting(None, ge=0)
    """Speed-dependent allowance (None: sigma_mps at every speed; in TOML, which has no null,
    set it equal to sigma_mps): the std at rest, rising linearly with the track's speed bound
    to sigma_mps at ``full_speed_mps`` (m/s) and above
    (``companion.traffic.tracking.manoeuvre_sigma_at``). A hovering helicopter does not turn
    its velocity round as one at 60 m/s does, and an aircraft reported at rest hovers or is on
    the ground, whatever its category says. A track with no velocity measured is fast by the
    bound only while ``init_speed_sigma_mps`` is at least full_speed_mps / 2."""
    full_speed_mps: float = setting(0.0, ge=0)
    steady_sigma_mps: float | None = setting(None, ge=0)
    """The allowance at full speed (m/s; at rest ``hover_sigma_mps`` as above) of a track that
    has been flying steadily: its estimated velocity changed by at most
    ``steady_accel_mps2`` per second over the last 5-20 s (``Track.recent_accel_mps2``).
    None (in TOML: equal to sigma_mps): sigma_mps whatever the track did. Real aircraft that
    have just been turning turn more (README, "Tracking traffic")."""
    steady_accel_mps2: float = setting(0.5, ge=0)
    max_speed_mps: float | None = setting(None, gt=0)
    """The fastest this kind flies (m/s; None: no limit). A track known to be faster (its
    speed estimate less two sigma above it: a "UAV" at 60 m/s) is not this kind, whatever its
    category says: it gets the "default" model."""

    def cross_field_errors(self) -> Iterator[tuple[str, str]]:
        """(key, what is wrong) for each broken rule of the speed-dependent allowance."""
        if self.hover_sigma_mps is not None:
            if self.hover_sigma_mps > self.sigma_mps:
                at_most = (
                    f"at most sigma_mps ({self.sigma_mps}); equal turns the speed dependence off"
                )
                yield "hover_sigma_mps", f"({self.hover_sigma_mps}) must be {at_most}"
            if not self.full_speed_mps > 0.0:
                yield (
                    "full_speed_mps",
                    f"must be > 0 with hover_sigma_mps, got {self.full_speed_mps}",
                )
        if self.steady_sigma_mps is not None and not (
            (self.hover_sigma_mps or 0.0) <= self.steady_sigma_mps <= self.sigma_mps
        ):
            yield (
                "steady_sigma_mps",
                (f"({self.steady_sigma_mps}) must lie between hover_sigma_mps and sigma_mps"),
            )


def _default_manoeuvres() -> dict[str, Manoeuvre]:
    # Keys: "default", "mavlink" (MAVLink vehicles), or an ADSB_EMITTER_TYPE number as a string.
    # 7, 9, 1 and 3 are calibrated on real ADS-B (bench/adsb_consistency.py, README "Motion
    # models on real traffic"): per kind the smallest model whose 99 % ellipses hold 99 % of the
    # later reports up to the committed horizon (15 s), held out one recording at a time. Every
    # kind's allowance is bounded by what it is seen to do: 4 m/s at rest (hovering, or on the
    # ground, whatever the category says), rising with the speed bound to the full allowance;
    # smaller for a track that has been flying steadily. "default" (any other emitter type, and
    # none) is fitted on every recording reported without a category. 14 and "mavlink" are
    # calibrated on the simulated intruders only.
    return {
        "default": Manoeuvre(50.0, 10.0, 4.0, 60.0, steady_sigma_mps=25.0),  # no category
        "7": Manoeuvre(25.0, 30.0, 4.0, 90.0, steady_sigma_mps=15.0),  # air ambulances
        "9": Manoeuvre(25.0, 10.0, 4.0, 30.0),  # gliders, circling in thermals
        "1": Manoeuvre(60.0, 10.0, 4.0, 90.0, steady_sigma_mps=25.0),  # survey, calibration
        "3": Manoeuvre(30.0, 5.0, 4.0, 30.0),  # airliners (noisy positions)
        "14": Manoeuvre(3.0, 10.0, max_speed_mps=40.0),  # UAV
        "mavlink": Manoeuvre(2.0, 10.0),
    }


def _calibrated_filter_q() -> dict[str, float]:
    # Filter q (m^2/s^3) of the kinds calibrated on real ADS-B; 14 and "mavlink" use
    # accel_psd_m2ps3.
    return {"default": 2.0, "1": 2.0, "3": 2.0, "7": 2.0, "9": 2.0}


def _calibrated_prediction_q() -> dict[str, float]:
    return {"default": 0.0, "1": 2.0, "3": 0.0, "7": 2.0, "9": 0.0}


@dataclass
class TrackingConfig:
    """Kalman tracking and track management (companion/tracking.py, track_manager.py)."""

    accel_psd_m2ps3: float = setting(0.5, ge=0)
    """Horizontal white-noise acceleration PSD q per axis (m^2/s^3)."""
    vert_accel_psd_m2ps3: float = setting(0.1, ge=0)
    predict_accel_psd_m2ps3: float | None = setting(0.05, ge=0)
    """Horizontal white-noise q of predictions (obstacles for the planner), beside the manoeuvre
    model; None: accel_psd_m2ps3. For manoeuvres correlated over T seconds with per-axis
    mean-square acceleration s2, the white-noise equivalent at horizon h <= T is
    q(h) = 3 s2 (h/4 - h^2/(15 T))."""
    manoeuvre: dict[str, Manoeuvre] = field(default_factory=_default_manoeuvres)
    """Per kind of traffic (``kind_of``: "mavlink", an ADS-B emitter type listed here, else
    "default"): the velocity change predictions allow for (a bounded-speed model: position
    uncertainty grows linearly, not as t^3, beyond tau). A kind missing here has none."""
    accel_psd_by_emitter: dict[str, float] = setting(
        factory=_calibrated_filter_q, ge=0, unit="m^2/s^3"
    )
    """Kind (as for ``manoeuvre``) -> horizontal filter q, overriding accel_psd_m2ps3."""
    predict_accel_psd_by_emitter: dict[str, float] = setting(
        factory=_calibrated_prediction_q, ge=0, unit="m^2/s^3"
    )
    """Kind -> horizontal q of predictions, overriding predict_accel_psd_m2ps3."""
    init_speed_sigma_mps: float = setting(40.0, gt=0)
    """Velocity sigma of a track started from a report without velocity (velocity taken 0)."""
    init_vspeed_sigma_mps: float = setting(5.0, gt=0)
    unknown_alt_sigma_m: float = setting(10000.0, gt=0)
    """Altitude sigma of a track none of whose reports carried an altitude."""
    delete_after_s: float = setting(20.0, gt=0)
    """A track with no update for this long (vehicle seconds) is deleted, or for
    ``coast_intervals`` of its report intervals when that is longer."""
    coast_intervals: float = setting(4.0, ge=0, unit="report intervals")
    """A confirmed track coasts (its prediction spreading) this many of its own report
    intervals (EWMA of the gaps) before it is deleted, at least ``delete_after_s``: a 0.1 Hz
    feed's aircraft for 40 s."""
    confirm_reports: int = setting(3, gt=0)
    """A new address starts a tentative track, confirmed by this many consistent reports in a
    row (each passes the track's gate or is explained by its own last reports:
    companion/traffic/kinematics.py), none more than ``confirm_gap_s`` after the one before;
    only confirmed tracks are planning obstacles. 3 confirm a 1 Hz ADS-B aircraft 2 s after its
    first report, a 0.1 Hz feed's after 20 s."""
    confirm_reports_corroborated: int = setting(2, gt=0)
    """Reports that confirm when the last two carry velocities that agree with their
    displacement (two independent measurements of one motion): 1 s at 1 Hz, 10 s at 0.1 Hz."""
    confirm_gap_s: float = setting(40.0, gt=0)
    """Vehicle seconds. A tentative track silent this long is deleted; a longer gap starts its
    run of reports again. 40 s lets a source that reports every 10 s lose two reports, and a
    ground network's glider (gaps of 20-35 s in the recordings) be confirmed."""
    plausible_speed_mps: float = setting(350.0, gt=0)
    """The fastest motion a report sequence may imply (m/s): a report beyond it from an
    address's last is not that aircraft (kinematics.reachable)."""
    plausible_accel_mps2: float = setting(20.0, gt=0)
    """The largest acceleration (m/s^2, about 2 g: a steep turn) an aircraft may show between
    three reports (kinematics.plausible); also the white acceleration of the position-only
    pass that makes a track's estimate again after a gate failure its reports explain."""
    velocity_check_prob: float = setting(0.999, gt=0, lt=1, unit="probability")
    """A report pair whose displacement disagrees with their reported velocities beyond this
    chi-square(2) probability (or a window of three beyond chi-square(6)'s) makes the address's
    velocity field distrusted: its velocities are not applied until three pairs agree."""
    reconfirm_s: float = setting(120.0, ge=0)
    """A deleted confirmed track that reports again within this (vehicle s), from where it
    could have got to, is confirmed at once."""
    max_tracks: int = setting(256, gt=0)
    """Bound on confirmed tracks. When full, a newly confirmed track replaces the farthest
    confirmed one from the ownship if it is nearer, else it stays tentative."""
    max_tentative: int = setting(1024, gt=0)
    """Bound on tentative tracks, apart: a flood of invented addresses fills this pool only.
    When full, a new address replaces the tentative track with the fewest reports (the oldest
    of those); tentative tracks never displace confirmed ones."""
    gate_prob: float = setting(0.999, gt=0, lt=1, unit="probability")
    """A report whose horizontal position is outside the track's prediction at this probability
    (squared Mahalanobis distance of the innovation beyond chi-square(2)) does not update the
    track: it is counted (dropped: gate) and starts, or updates, a competing hypothesis for the
    address. A hypothesis confirmed in turn is an obstacle too (named ``<id>#2``); the one that
    goes on being reported outlives the other."""
    hover_prob: float = setting(0.99, ge=0, lt=1, unit="probability")
    """A track whose estimated horizontal velocity is inside this probability's ellipse about
    zero (its velocity covariance; chi-square(2)) and whose speed bound is at most
    ``hover_speed_mps`` is taken to hover beyond the committed horizon: there its predicted
    mean stops with the capped covariance instead of drifting on with a velocity that is noise
    (``Track.hovering``). 0: means always drift on; without a committed horizon
    (``planning.committed_horizon_s``) nothing is capped and nothing stops. The guarantee's
    horizon is unchanged (planner/chance.py)."""
    ground_types: list[int] = setting(factory=lambda: [17, 18], ge=0, le=255)
    """ADS-B emitter types on the ground (surface emergency and service vehicles): not an
    airborne threat where the route is at altitude (``TrackManager.set_ground_points``). Only
    the category decides: ADSB_VEHICLE has no on-ground flag, and ADS-B altitude noise (15 m,
    more for pressure altitude) cannot tell a target at 0 m from one at the route's 30 m."""
    hover_speed_mps: float = setting(3.0, ge=0)
    """The speed bound (m/s, ``tracking.speed_bound_mps``: estimate plus two sigma) below which
    a track may be taken to hover: one whose velocity is not known yet (position-only reports)
    is "indistinguishable from zero" without being slow."""
    mixture: bool = False
    """Predict a track that has been turning steadily as a mixture (companion/traffic/turns.py):
    along the arc of its estimated turn rate with weight ``mixture_turn_weight``, and straight
    otherwise, each with a fraction of the kind's allowance; the planner shares each
    obstacle's alpha among the two (planner/chance.py). Off: one Gaussian per track (README,
    "Mixture predictions": measured on the real recordings, not better)."""
    mixture_turn_weight: float = setting(0.95, gt=0, lt=1, unit="probability")
    mixture_turn_sigma_fraction: float = setting(0.7, gt=0, le=1, unit="fraction")
    """The turning component's manoeuvre allowance, as a fraction of the kind's."""
    mixture_straight_sigma_fraction: float = setting(0.8, gt=0, le=1, unit="fraction")
    """The straight component's, likewise (the four mixture settings: fitted on the real
    recordings, bench/adsb_mixture.py)."""
    mixture_min_turn_rate_rps: float = setting(0.05, ge=0, unit="rad/s")
    """A track turns (gets the mixture) when its heading has changed at least this fast over
    the last ``mixture_window_s`` (least-squares slope of its velocity estimates' heading)."""
    mixture_window_s: float = setting(10.0, gt=0)
    turn_window_s: float = setting(30.0, gt=0, le=35.0)
    """The window (s, at most the 35 s of velocity estimates a track keeps) over which the
    picture measures each track's turn rate for the escape (``TrafficPicture.turn_rates_rps``,
    ``route_planning.turn_rates``): the slope of its velocity estimates' heading, as the
    mixture's, over a window long enough for three reports of a 0.1 Hz feed."""
    set_aside_prob: float = setting(1e-4, ge=0, lt=1, unit="probability")
    """An intruder whose probability of being inside the ownship's altitude band (widened by
    vertical_margin_m) stays below this over the planning horizon is set aside (not an obstacle)."""
    vertical_margin_m: float = setting(100.0, ge=0)

    def kind_of(self, source: str, emitter_type: int | None) -> str:
        """The key of the per-kind tables for a track: "mavlink" for another MAVLink vehicle, an
        ADS-B emitter type listed in ``manoeuvre``, else "default"."""
        if source == "mavlink":
            return "mavlink"
        key = str(emitter_type)
        return key if emitter_type is not None and key in self.manoeuvre else "default"


@dataclass
class PlanningConfig:
    """Route planning with CC-RRT* (planner/) for the companion (companion/route_planning.py)."""

    risk_delta: float = setting(0.05, gt=0, lt=1, unit="probability")
    """Total risk bound Delta per time step, shared as Delta / B over the B intruders (Eq. 10).
    Every uploaded route passes the check at this bound, and the monitor replans when the route
    ahead no longer does."""
    risk_model: str = setting("halfplane", choices=RISK_MODELS)
    """The risk domain (planner/chance.py): "halfplane", the linear-chance-constraint domain
    (Phi^-1(1 - alpha) sigmas: 1.64 at 5 %), or "ellipse", the paper's chi-square ellipse
    (Eq. 9, sqrt(F^-1(1 - alpha, 2)) sigmas: 2.45 at 5 %). Both bound P(loss of separation) per
    instant by alpha_i, the companion's guarantee; only the ellipse also bounds a whole route
    past a static obstacle (bench/risk_models.py). The encounter suite measures both (README,
    "Encounters")."""
    plan_risk_fraction: float = setting(0.5, gt=0, le=1, unit="fraction")
    """Routes are planned at this fraction of Delta (larger risk domains), so a fresh route keeps
    a margin and small prediction updates do not make it fail at once (replan hysteresis)."""
    fence_file: str | None = None
    """GeoJSON fence (WGS84; companion/airspace.py) for a vehicle that keeps none; its zones
    are added to the vehicle's own."""
    read_fence: bool = True
    """Download the vehicle's fence (mission type FENCE), its fence parameters and rally points
    at start and plan inside the fence."""
    start_reads_s: float = setting(5.0, gt=0)
    """The one deadline (timebase s from HOME_POSITION) of the start's reads of the fence, the
    fence parameters and the rally points, made side by side while the first route is planned;
    what has not arrived by then is reported and left out, and the vehicle is not armed before
    (runner, "the start's optional reads")."""
    fence_refresh_s: float | None = setting(10.0, ge=0)
    """Vehicle seconds between re-reads of the vehicle's FENCE mission in flight (a fence
    changed by a ground station applies from the next check); 0 (or None): read once, at
    start. A re-read holds the loop up to about 2.5 s when messages are lost (its timeouts,
    runner.FENCE_REFRESH), about 0.05 s otherwise."""
    fence_margin_m: float = setting(10.0, ge=0)
    """Routes keep this far (m) from every fence boundary when planned, half of it when
    checked: the autopilot's fence margin (ArduPilot FENCE_MARGIN, 2 m by default) plus the
    expected path deviation."""
    plan_margin_m: float = setting(10.0, ge=0)
    """Routes are planned this much farther (m) from every risk domain than the check asks:
    with plan_risk_fraction, the margin that keeps a fresh route passing its checks while
    the next reports move the predictions by a few metres (a smaller risk alone moves the
    ellipse's edge by about 3 % of its size)."""
    protected_radius_m: float = setting(50.0, gt=0)
    """Horizontal separation that counts as a loss of separation (the obstacles' radius r)."""
    committed_horizon_s: float | None = setting(15.0, gt=0)
    """T_c (vehicle s): the chance constraint holds with the full predicted covariance over the
    next T_c seconds; beyond, routes are checked against the covariance capped at T_c
    (planner/chance.py states the guarantee). It must cover what the vehicle flies before a new
    check can change its route: the monitor period and report interval (about 1 s), the replan
    latency (under 1 s), and the braking to a hold (about 4 s at 10 m/s). None: no cap."""
    cruise_speed_mps: float = setting(10.0, gt=0)
    length_weight: float = setting(1.0, ge=0, unit="1")
    """Route cost: flight time + length_weight x (distance / cruise speed). 1 weighs a second
    of delay and a second's worth of extra distance alike, so a route lets traffic pass by
    slowing or hovering rather than by flying a detour to lose time."""
    alt_rel_m: float = setting(30.0, gt=0)
    """Route altitude relative to home (m)."""
    goal_radius_m: float = setting(5.0, gt=0)
    time_budget_s: float = setting(0.1, gt=0)
    """Wall-clock planning budget per plan (CC-RRT* stops at this or max_iterations), shared by
    the departure times tried side by side (loop.wait_options_s)."""
    refine_s: float = setting(0.02, ge=0)
    """After the first route is found, CC-RRT* improves it for at most this long (wall s):
    replan latency counts, and shortcutting removes most of a first route's detours."""
    restart_s: float = setting(0.015, gt=0)
    """A search that has found no route after this long (wall s) starts a fresh tree: with
    crossing traffic, fresh trees find routes that a long search misses (planner/rrt.py)."""
    shortcut_budget_s: float = setting(0.01, ge=0)
    """Wall-clock limit on shortcutting a planned route (each shortcut is checked exactly)."""
    max_iterations: int = setting(20_000, gt=0)
    executor: str = setting("process", choices=("process", "inline"))
    """Where plans are computed: "process" (a worker process: the MAVLink receive thread never
    waits for the planner) or "inline" (in the companion's own process)."""
    work_rate_hz: float | None = setting(None, gt=0)
    """Count the planning budgets (time_budget_s, refine_s, restart_s, shortcut_budget_s) in
    planner work instead of wall seconds: iterations / work_rate_hz. The same seed then gives
    the same route on any machine and under any load (the lock-step simulation uses it);
    None: wall seconds, the latency a real flight needs."""
    check_dt_s: float = setting(0.5, gt=0)
    """Time step of the moving-obstacle checks (the check is continuous between steps)."""
    margin_m: float = setting(1000.0, gt=0)
    """The planning box is the start-goal box grown by this much on every side."""
    brake_decel_mps2: float = setting(2.5, gt=0)
    """Deceleration the autopilot uses to stop at a position target (m/s^2): the replan point
    is put beyond the braking distance, so the vehicle keeps cruising while the new mission
    uploads and flies the checked timing."""
    near_route_m: float = setting(300.0, ge=0)
    """A new intruder predicted to pass within this of the remaining route triggers a replan."""
    seed: int = setting(0, ge=0, lt=2**32)

    @property
    def risk(self) -> RiskModel:
        """The risk model named by ``risk_model`` (``planner.chance.RISK_MODELS``)."""
        return risk_model_named(self.risk_model)

    def cross_field_errors(self) -> Iterator[tuple[str, str]]:
        """(key, what is wrong) for each broken rule between the planning fields: every
        obstacle's alpha_i <= risk_delta must be one the risk model allows."""
        model = self.risk
        if not model.admits(self.risk_delta):
            limit = f"below {model.alpha_limit:g} with the {model.name} risk model"
            yield "risk_delta", f"must be {limit}, got {self.risk_delta}"


@dataclass
class MissionConfig:
    """Mission building and transfer (companion/mission_items.py, mission_client.py)."""

    acceptance_radius_m: float = setting(3.0, gt=0)
    final_action: str = setting("land", choices=("land", "loiter", "rtl"))
    """What the mission does at the goal: "land", "loiter" or "rtl"."""
    takeoff_climb_mps: float = setting(2.5, gt=0)
    """Assumed climb rate while taking off (ArduCopter WPNAV_SPEED_UP default), for timing."""
    takeoff_mission_alt_m: float = setting(3.0, gt=0)
    """After a GUIDED take-off (ArduCopter), the mission mode is entered above this height (m
    above home); the mission's take-off item finishes the climb."""
    step_timeout_s: float = setting(1.5, gt=0)
    item_timeout_s: float = setting(0.25, gt=0)
    retries: int = setting(10, ge=0)
    """Tries after the first of one handshake (a request and its reply). Over a link that drops
    30 % each way a handshake fails 51 % of the time: 6 tries leave one of about 57 handshakes
    failed (a mission's upload and verifying download are about 20), 11 one in about 1600; on
    a dead link the cost is 11 step timeouts, within upload_deadline_s."""
    upload_deadline_s: float = setting(30.0, gt=0)
    """One upload attempt (MISSION_COUNT to the verifying download) ends by this deadline
    (timebase seconds: wall, or sim seconds in lock-step)."""
    upload_retries: int = setting(3, ge=0)
    """A failed upload is tried again this many times, after growing pauses
    (loop.retry_pause_s, doubling); then the safe action (loop.no_path_action) follows."""
    uploader: str = setting("pymavlink", choices=("pymavlink", "mavsdk"))
    """"pymavlink" or "mavsdk" (MAVSDK-Python 4.x MissionRaw)."""
    mavsdk_connect: str | None = None
    """MAVSDK connection URL for the mavsdk uploader (e.g. udpout://127.0.0.1:14550); None
    derives it from link.connect with companion.mavlink.mavsdk_uploader.mavsdk_url (not possible for
    udpin:, whose port the link holds: give MAVSDK a port of its own)."""


@dataclass
class LoopConfig:
    """The plan -> upload -> monitor -> replan loop (companion/guidance/machine.py, runner.py)."""

    monitor_hz: float = setting(2.0, gt=0)
    no_path_action: str = setting("hold", choices=("hold", "rtl", "rally"))
    """Safe action when no feasible route exists: "hold" (hold at a point whose approach and a
    hover of hold_check_s pass the risk check: here if possible, else the nearest such point)
    or "rtl" (the autopilot's return to launch, not risk-checked), or "rally" (the nearest of
    the vehicle's rally points whose straight approach and a hover of hold_check_s there pass
    the check; a hold as "hold" when none does). Plans to the goal go on every tick, from the
    hold or rally point."""
    escape: bool = False
    """When no hold point passes the check either: True escapes, flying to the hold candidate
    whose approach and hover are least exposed to the intruders and their turns, chosen again
    at each attempt, plans from the way there; False (the default) holds at the candidate with
    the smallest risk bound (but see ``escape_turn_rps``). Off by default: of the campaign's 14
    old losses of the radius it left 5 (10 without it), but in its first 105 encounters it had
    5 NMACs against 1, and 6 against 0 with its fan centred on each track's turn (README "No
    hold passes either")."""
    escape_turn_rps: float = setting(0.1, ge=0, unit="rad/s")
    """Escape (as ``escape``) also when a track in the picture has been turning at least this
    fast (``TrafficPicture.turn_rates_rps``; 0: never): 0.1 rad/s, about 6 deg/s, twice a
    standard-rate turn, is circling (a glider in its thermal, an orbit), not a course change.
    The least-risk hold ranks the candidates by the straight-line prediction, and a circling
    aircraft comes round its circle through the hold that prediction favours; the escape's fan
    of turns is centred on the turn it has been flying. The campaign's intruders, whose
    escapes did worse, turned at most 0.055 rad/s there."""
    wait_options_s: list[float] = setting(factory=lambda: [10.0, 25.0], gt=0)
    """Routes that wait this many vehicle seconds at the replan point before leaving are
    searched side by side with the one leaving at once; the earliest arrival wins (the wait is
    part of the checked route)."""
    report_check_interval_s: float = setting(0.05, gt=0)
    """A traffic report wakes the monitor for a check at once, at most this often (wall s); a
    new track always does. Bounds the replan latency from a report without a check per report."""
    hold_check_s: float = setting(30.0, gt=0)
    """How long a hold point must stay clear of every risk domain (vehicle seconds)."""
    settle_s: float = setting(5.0, ge=0)
    """On the ground, wait this long (vehicle s) after the traffic intake starts listening
    before the first plan, so that it sees the traffic that is there (ADS-B reports come at
    about 1 Hz)."""
    retry_pause_s: float = setting(1.0, gt=0)
    """First pause (vehicle s) before retrying a refused or failed step (upload, arming, mode);
    it doubles with each further failure, up to 16 s."""
    takeoff_timeout_s: float = setting(20.0, gt=0)
    """Armed in the mission mode but still on the ground after this long (vehicle s): disarm,
    retry later."""
    connect_timeout_s: float = setting(60.0, gt=0)
    """Time (timebase s) to find the autopilot, a position fix and its home; requests are
    repeated with growing pauses meanwhile."""
    fly: bool = False
    """Arm, take off and switch to the mission mode after the first upload."""
    event_log: str | None = None
    """JSON-lines event log of every plan, upload and replan (None: none)."""
    initial_latency_s: float = setting(0.5, ge=0)
    """Assumed plan + upload latency (wall s) before one has been measured."""
    max_duration_s: float | None = setting(None, gt=0)
    """Stop after this many wall seconds (None: run until the goal is reached)."""


@dataclass
class CompanionConfig:
    """All of the companion's configuration, one section per component."""

    link: LinkConfig = field(default_factory=LinkConfig)
    intake: IntakeConfig = field(default_factory=IntakeConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)


class ConfigError(ValueError):
    """A configuration file or value is wrong; the message names the file and the key."""


def load_config(path: str | Path | None = None) -> CompanionConfig:
    """Read a TOML file into a ``CompanionConfig`` (defaults for what it leaves out).

    Raises ConfigError naming the file and the key for unknown keys and wrongly typed values.
    """
    if path is None:
        return CompanionConfig()
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return config_from_dict(data, where=str(path))


def config_from_dict(data: dict[str, Any], where: str = "config") -> CompanionConfig:
    """Build a ``CompanionConfig`` from nested dicts (as TOML gives them) and check its values."""
    cfg = _build(CompanionConfig, data, where, "")
    validate(cfg, where)
    return cfg


def validate(cfg: CompanionConfig, where: str = "config") -> None:
    """Raise ConfigError naming the first key whose value breaks its declaration (``Spec``) or
    a cross-field rule (``cross_field_errors``); sections in order, each field before the rules
    of the dataclass that holds it."""
    first = next(_problems(cfg, ""), None)
    if first is not None:
        key, problem = first
        raise ConfigError(f"{where}: {key} {problem}")


def _problems(obj: Any, path: str) -> Iterator[tuple[str, str]]:
    """(key, what is wrong) for every broken declaration in a config dataclass, depth first."""
    for f in dataclasses.fields(obj):
        yield from _value_problems(getattr(obj, f.name), spec_of(f), _join(path, f.name))
    if hasattr(obj, "cross_field_errors"):
        for name, problem in obj.cross_field_errors():
            yield _join(path, name), problem


def _value_problems(value: Any, spec: Spec | None, key: str) -> Iterator[tuple[str, str]]:
    if value is None:  # an optional key left unset
        return
    if dataclasses.is_dataclass(value):
        yield from _problems(value, key)
    elif isinstance(value, dict):
        for k, v in value.items():
            yield from _value_problems(v, spec, f"{key}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _value_problems(v, spec, f"{key}[{i}]")
    elif spec is not None:
        problem = spec.problem(value)
        if problem is not None:
            yield key, problem


def _build(cls: type, data: Any, where: str, key_path: str) -> Any:
    label = key_path or "top level"
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: [{label}] must be a table, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {_join(key_path, unknown[0])!r}"
            f" (known in [{label}]: {', '.join(sorted(fields))})"
        )
    obj = cls()
    for name, value in data.items():
        full = _join(key_path, name)
        current = getattr(obj, name)
        setattr(obj, name, _convert(hints[name], value, current, where, full))
    return obj


def _join(key_path: str, name: str) -> str:
    return f"{key_path}.{name}" if key_path else name


def _convert(tp: Any, value: Any, current: Any, where: str, key: str) -> Any:
    """Check and convert one TOML value to the field type ``tp``."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (types.UnionType, typing.Union):
        inner = [a for a in args if a is not type(None)]
        # TOML has no null; an optional field is set by giving its value.
        return _convert(inner[0], value, current, where, key)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, where, key)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: {key} must be a table")
        val_tp = args[1]
        merged = dict(current or {})
        for k, v in value.items():
            base = merged.get(str(k))
            if dataclasses.is_dataclass(val_tp) and base is not None:
                # A partial table overrides the given fields of the existing entry.
                base_dict = dataclasses.asdict(base)
                unknown = [f for f in v if f not in base_dict] if isinstance(v, dict) else []
                if unknown:
                    raise ConfigError(f"{where}: unknown key {key}.{k}.{unknown[0]!r}")
                given = {f: x for f, x in base_dict.items() if x is not None}  # no TOML null
                merged[str(k)] = _build(val_tp, {**given, **v}, where, f"{key}.{k}")
            else:
                merged[str(k)] = _convert(val_tp, v, None, where, f"{key}.{k}")
        return merged
    if origin is list:
        if not isinstance(value, list):
            raise ConfigError(f"{where}: {key} must be a list, got {value!r}")
        return [_convert(args[0], v, None, where, f"{key}[{i}]") for i, v in enumerate(value)]
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {key} must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: {key} must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: {key} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: {key} must be finite, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: {key} must be a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: {key}: unsupported field type {tp!r}")  # pragma: no cover

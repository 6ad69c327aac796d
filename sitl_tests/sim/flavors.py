"""Autopilot flavors: what differs between the simulated ArduCopter and the simulated PX4.

Everything flavour-specific lives here as data (one frozen dataclass per flavour), so the mission
server, the vehicle and the main loop ask ``flavor.x`` instead of testing the flavour's name.

Sources:

- ArduCopter: ``../shared/notes/mavlink-facts.md`` (an ArduCopter 4.7.0-dev SITL measured on this
  kind of machine): HEARTBEAT custom_mode STABILIZE 0, AUTO 3, GUIDED 4, LOITER 5, RTL 6, LAND 9;
  base_mode 0x59 disarmed / 0xd9 armed; MISSION_REQUEST (id 40) for items, re-request every 1.0 s,
  cancel at about 8 s with MISSION_ACK 15 and "Mission upload timeout"; 650 items; seq 0 is home;
  frames reported back in their non-INT form. Speeds and radii are ArduCopter's parameter defaults
  (WPNAV_SPEED 1000 cm/s, WPNAV_RADIUS 200 cm, WPNAV_ACCEL 250 cm/s/s, WPNAV_SPEED_UP 250 cm/s,
  WPNAV_SPEED_DN 150 cm/s, LAND_SPEED 50 cm/s, RTL_ALT 1500 cm).
- PX4: ``src/modules/commander/px4_custom_mode.h`` (PX4-Autopilot) defines ``union
  px4_custom_mode { struct { uint16_t reserved; uint8_t main_mode; uint8_t sub_mode; }; uint32_t
  data; }``, so custom_mode = main_mode << 16 | sub_mode << 24, with main modes MANUAL 1, ALTCTL 2,
  POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7 and AUTO sub modes READY 1, TAKEOFF 2,
  LOITER 3, MISSION 4, RTL 5, LAND 6. ``src/modules/mavlink/mavlink_mission.h`` sets
  MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT = 250000 us and MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT =
  5000000 us; ``mavlink_mission.cpp`` writes an upload to the inactive dataman slot and switches
  only when the last item has arrived (atomic), ignores out-of-sequence items, aborts with
  STATUSTEXT "Operation timeout" and no MISSION_ACK. Speeds are PX4 parameter defaults
  (MPC_XY_CRUISE 5 m/s, MPC_ACC_HOR 3 m/s/s, MPC_Z_V_AUTO_UP 3 m/s, MPC_Z_V_AUTO_DN 1.5 m/s,
  MPC_LAND_SPEED 0.7 m/s, NAV_ACC_RAD 2 m, MIS_TAKEOFF_ALT 2.5 m, RTL_RETURN_ALT 60 m).
  ``src/modules/mavlink/mavlink_main.cpp`` configures the ADSB_VEHICLE stream at unlimited rate in
  MAVLINK_MODE_NORMAL, so PX4 forwards traffic without a request. Measured on the PX4 1.15
  SITL: disarmed, a new HOME_POSITION at its position estimate about every 0.2 s (149 in 28 s),
  fixed at arming (``estimate_update_s``; the walk in ``estimate.py``).
- The MAVLink mission protocol page (https://mavlink.io/en/services/mission.html, "Timeouts and
  Retries"): default timeout 1500 ms, 250 ms for mission items, 5 retries. The default
  re-request interval of both flavours (``--rerequest-s`` unset) is those 250 ms.
"""

from __future__ import annotations

from dataclasses import dataclass

# MAVLink enum values used across the sim (common.xml).
MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128

ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "LAND": 9,
    "BRAKE": 17,
}


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """Pack PX4's ``union px4_custom_mode`` (px4_custom_mode.h) into HEARTBEAT.custom_mode."""
    return (main_mode & 0xFF) << 16 | (sub_mode & 0xFF) << 24


def px4_split_custom_mode(custom_mode: int) -> tuple[int, int]:
    """Return (main_mode, sub_mode) of a PX4 custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MODES: dict[str, int] = {
    "POSCTL": px4_custom_mode(PX4_MAIN_POSCTL),
    "TAKEOFF": px4_custom_mode(PX4_MAIN_AUTO, 2),
    "LOITER": px4_custom_mode(PX4_MAIN_AUTO, 3),  # PX4 "Hold"
    "AUTO": px4_custom_mode(PX4_MAIN_AUTO, 4),  # PX4 "Mission"
    "RTL": px4_custom_mode(PX4_MAIN_AUTO, 5),
    "LAND": px4_custom_mode(PX4_MAIN_AUTO, 6),
    # PX4 has no GUIDED mode; offboard/reposition commands fly in Hold. Mapped to Hold.
    "GUIDED": px4_custom_mode(PX4_MAIN_AUTO, 3),
}


@dataclass(frozen=True)
class Flavor:
    """Everything that differs between the two simulated autopilots (units in the names)."""

    name: str
    autopilot: int
    modes: dict[str, int]
    boot_mode: str
    # mission protocol
    home_at_seq0: bool  # ArduPilot: seq 0 is home, missions fly from seq 1
    atomic_upload: bool  # PX4: new mission replaces the old only when complete
    request_int: bool  # request items with MISSION_REQUEST_INT (PX4) or MISSION_REQUEST (ArduPilot)
    out_of_sequence_ack: bool  # ArduPilot answers an out-of-sequence item with ACK 13
    upload_timeout_s: float  # no progress for this long cancels the upload
    timeout_ack: bool  # ArduPilot sends ACK 15 on timeout, PX4 only a STATUSTEXT
    timeout_text: str
    default_max_items: int
    report_non_int_frames: bool  # ArduPilot reports frame 6 back as 3
    # vehicle
    cruise_speed_mps: float
    accel_mps2: float
    climb_mps: float
    descent_mps: float
    land_speed_mps: float
    acceptance_radius_m: float
    takeoff_alt_m: float  # PX4 MIS_TAKEOFF_ALT, used when a takeoff gives no altitude
    rtl_alt_m: float
    arming_refused_result: int  # MAV_RESULT for a refused arming
    armable_modes: tuple[str, ...]
    adsb_needs_request: bool  # ArduPilot: no ADSB_VEHICLE on a link until interval for 246 set
    adsb_max_rate_hz: float  # ArduPilot re-sends its traffic list at most about 1 Hz
    adsb_list_radius_m: float  # ArduPilot ADSB_LIST_RADIUS; PX4 forwards everything (inf)
    adsb_flags: int  # ADSB_VEHICLE flags as the autopilot re-sends its traffic
    set_current_command: bool  # MAV_CMD_DO_SET_MISSION_CURRENT supported (PX4 1.15: no)
    auto_takeoff_on_ground: bool  # AUTO/Mission starts a take-off from the ground by itself
    guided_speed_mps: float  # speed of a reposition / GUIDED target when none is given
    disarm_idle_s: float  # armed on the ground without taking off: disarms after this long
    # PX4, disarmed: a new position estimate, and the home with it, this often (s; None: the
    # home stays put). sitl_tests/sim/estimate.py
    estimate_update_s: float | None
    version: tuple[int, int, int]

    def custom_mode(self, mode: str) -> int:
        """custom_mode of a generic mode name."""
        return self.modes[mode]

    def mode_from_custom(self, custom_mode: int) -> str | None:
        """Generic mode name of a custom_mode, or None if this flavour has no such mode."""
        if self.name == "px4":
            main, sub = px4_split_custom_mode(custom_mode)
            if main == PX4_MAIN_AUTO and sub == 0:
                return None
            custom_mode = px4_custom_mode(main, sub if main == PX4_MAIN_AUTO else 0)
        for mode, value in self.modes.items():
            if value == custom_mode and not (self.name == "px4" and mode == "GUIDED"):
                return mode
        return None

    def base_mode(self, mode: str, armed: bool) -> int:
        """HEARTBEAT.base_mode: ArduCopter always 0x59 (+0x80 armed); PX4 by mode kind."""
        if self.name == "ardupilot":
            flags = (
                MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | MAV_MODE_FLAG_GUIDED_ENABLED
                | MAV_MODE_FLAG_STABILIZE_ENABLED
                | MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            )
        elif mode == "POSCTL":
            flags = (
                MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                | MAV_MODE_FLAG_STABILIZE_ENABLED
            )
        else:
            flags = (
                MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | MAV_MODE_FLAG_AUTO_ENABLED
                | MAV_MODE_FLAG_GUIDED_ENABLED
                | MAV_MODE_FLAG_STABILIZE_ENABLED
            )
        return flags | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)

    def flight_sw_version(self) -> int:
        """AUTOPILOT_VERSION.flight_sw_version: major<<24 | minor<<16 | patch<<8 | type."""
        major, minor, patch = self.version
        return major << 24 | minor << 16 | patch << 8 | 0xFF


ARDUPILOT = Flavor(
    name="ardupilot",
    autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes=ARDUCOPTER_MODES,
    boot_mode="STABILIZE",
    home_at_seq0=True,
    atomic_upload=False,
    request_int=False,
    out_of_sequence_ack=True,
    upload_timeout_s=8.0,
    timeout_ack=True,
    timeout_text="Mission upload timeout",
    default_max_items=650,
    report_non_int_frames=True,
    cruise_speed_mps=10.0,
    accel_mps2=2.5,
    climb_mps=2.5,
    descent_mps=1.5,
    land_speed_mps=0.5,
    acceptance_radius_m=2.0,
    takeoff_alt_m=10.0,
    rtl_alt_m=15.0,
    arming_refused_result=4,  # MAV_RESULT_FAILED, with "PreArm: ..." STATUSTEXT
    armable_modes=("STABILIZE", "GUIDED", "LOITER"),
    adsb_needs_request=True,
    adsb_max_rate_hz=1.0,
    adsb_list_radius_m=2000.0,
    adsb_flags=0x1FF,  # with SIMULATED (SIM_ADSB)
    set_current_command=True,
    auto_takeoff_on_ground=False,  # needs throttle or AUTO_OPTIONS 2 (measured)
    guided_speed_mps=10.0,  # WPNAV_SPEED, whatever speed the mission set (measured)
    disarm_idle_s=10.0,  # DISARM_DELAY
    estimate_update_s=None,
    version=(4, 7, 0),
)

PX4 = Flavor(
    name="px4",
    autopilot=MAV_AUTOPILOT_PX4,
    modes=PX4_MODES,
    boot_mode="LOITER",
    home_at_seq0=False,
    atomic_upload=True,
    request_int=True,
    out_of_sequence_ack=False,
    upload_timeout_s=5.0,
    timeout_ack=False,
    timeout_text="Operation timeout",
    default_max_items=500,  # dataman.h: CONFIG_NUM_MISSION_ITMES_SUPPORTED, board-set; assumed
    report_non_int_frames=False,
    cruise_speed_mps=5.0,
    accel_mps2=3.0,
    climb_mps=3.0,
    descent_mps=1.5,
    land_speed_mps=0.7,
    acceptance_radius_m=2.0,
    takeoff_alt_m=2.5,
    rtl_alt_m=60.0,
    arming_refused_result=1,  # MAV_RESULT_TEMPORARILY_REJECTED
    armable_modes=("LOITER", "AUTO", "POSCTL", "TAKEOFF", "GUIDED"),
    adsb_needs_request=False,
    adsb_max_rate_hz=float("inf"),
    adsb_list_radius_m=float("inf"),
    adsb_flags=0x3F,  # PX4's own re-send: no VERTICAL_VELOCITY_VALID (measured)
    set_current_command=False,
    auto_takeoff_on_ground=True,
    guided_speed_mps=5.0,  # MPC_XY_CRUISE
    disarm_idle_s=10.0,  # COM_DISARM_PRFLT
    estimate_update_s=0.2,  # 149 HOME_POSITION in 28 s disarmed (measured, 1.15 SITL)
    version=(1, 15, 0),
)

FLAVORS: dict[str, Flavor] = {"ardupilot": ARDUPILOT, "px4": PX4}

#: Default re-request interval of both flavours: the mission protocol page's item timeout.
PROTOCOL_ITEM_TIMEOUT_S = 0.25

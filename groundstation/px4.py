"""PX4's rules: what the ground station, the mock and the SITL launcher rely on PX4 doing.

Each rule is a constant or a small function. Its docstring names where PX4 has it (a
parameter, or a file of PX4-Autopilot), its value, and what the ground station does because
of it. Parameter defaults are PX4 v1.14's; behaviour was observed on PX4 SITL main 752ecd3d
(SIH and simulator_mavlink) where it says so. The mock imitates PX4 by these same names
(`mock/autopilot.py`, `mock/px4_params.py`), so one change here moves the ground station and
the mock together. The fleet's own parameter files are `firmware_params/`.

It imports nothing of the project: model, fleet/, mission/, mock/ and sitl/ all read it.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

# ---------------------------------------------------------------------- modes and commands

MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "TAKEOFF": (4, 2),
    "HOLD": (4, 3),
    "MISSION": (4, 4),
    "RTL": (4, 5),
    "LAND": (4, 6),
    "OFFBOARD": (6, 0),
}
"""PX4's flight modes as (main, sub) custom-mode numbers (`src/modules/commander/
px4_custom_mode.h`: PX4_CUSTOM_MAIN_MODE, PX4_CUSTOM_SUB_MODE_AUTO). The ground station
enters OFFBOARD with DO_SET_MODE (:func:`set_mode_params`); the mock reports and takes the
same numbers."""

BASE_MODE_CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
"""base_mode bit 1: set in PX4's HEARTBEAT (base_mode 29 disarmed, 157 armed; without it
MAVSDK reads the mode UNKNOWN) and in DO_SET_MODE's param1, where PX4 takes the custom mode."""


def custom_mode(main: int, sub: int) -> int:
    """HEARTBEAT.custom_mode of a (main, sub) mode: main << 16 | sub << 24 (`px4_custom_mode`
    union: reserved uint16, main_mode uint8, sub_mode uint8); Hold is 0x03040000."""
    return (main << 16) | (sub << 24)


def set_mode_params(mode: str) -> tuple[int, int, int]:
    """DO_SET_MODE params 1–3 for `mode` (`Commander::handle_command`): the custom-mode flag,
    main, sub; OFFBOARD is (1, 6, 0)."""
    main, sub = MODES[mode]
    return BASE_MODE_CUSTOM_MODE_ENABLED, main, sub


FORCE_DISARM_MAGIC = 21196
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that disarms even in the air (`Commander.cpp`): MAVSDK's
kill sends it; the mock disarms on it, and refuses a plain disarm in the air."""

MIS_TAKEOFF_ALT_M = 2.5
"""MIS_TAKEOFF_ALT (`navigator`): the take-off height above home of NAV_TAKEOFF with a NaN
altitude, as MAVSDK's take-off sends it; the mock climbs to it."""

# ---------------------------------------------------------------------- offboard

COM_OF_LOSS_T_S = 1.0
"""COM_OF_LOSS_T (`src/modules/commander/commander_params.yaml`), PX4's default and the
fleet's: the offboard signal is lost once the last setpoint is this old
(:func:`offboard_signal_lost`). The fleet file's `limits.offboard_loss_timeout_s` defaults to
it: SAFETY holds the reachable vehicles until a lost one's last message + this, when its own
offboard-loss Land starts, and a vehicle silent for longer is given up as unreachable."""


def offboard_signal_lost(setpoint_age_s: float, com_of_loss_t_s: float = COM_OF_LOSS_T_S) -> bool:
    """Commander's offboard check: lost once the last setpoint is older than COM_OF_LOSS_T.
    Armed and lost, OFFBOARD is TEMPORARILY_REJECTED; in OFFBOARD, the failsafe takes over
    (:data:`OFFBOARD_LOSS_MODES`). One live setpoint is enough to enter OFFBOARD (seen on
    SITL); disarmed, PX4 takes the mode without a stream."""
    return setpoint_age_s > com_of_loss_t_s


def offboard_loss_starts_s(last_heard_s: float, com_of_loss_t_s: float = COM_OF_LOSS_T_S) -> float:
    """When a vehicle last heard at `last_heard_s` falls into its offboard-loss failsafe: the
    SAFETY hold lasts until then for the lost vehicle, so all start down together."""
    return last_heard_s + com_of_loss_t_s


OFFBOARD_PRESTREAM_S = 1.2
"""Setpoints streamed before arming and OFFBOARD: PX4's docs ask for a stream above 2 Hz for
more than 1 s before the switch (SITL accepts it after one setpoint); the runner sends
ground-hold setpoints this long first (`RunnerConfig.prearm_stream_s`)."""

OFFBOARD_LOSS_MODES: dict[int, str] = {
    0: "POSCTL",
    1: "POSCTL",
    2: "POSCTL",
    3: "RTL",
    4: "LAND",
    5: "HOLD",
}
"""COM_OBL_RC_ACT → the mode the offboard-loss failsafe switches to: 0 Position (seen on
SITL), 3 RTL, 4 Land, 5 Hold; 1 Altitude and 2 Manual the mock flies as Position; 6 terminate
and 7 disarm stop the motors (:data:`FAILSAFE_DISARM_ACTIONS`). The fleet sets 4, Land, so a
vehicle the ground station lost descends in step with SAFETY."""

DATALINK_LOSS_MODES: dict[int, str] = {1: "HOLD", 2: "RTL", 3: "LAND"}
"""NAV_DLL_ACT → the mode the data-link-loss failsafe switches to after COM_DL_LOSS_T without a
GCS heartbeat (0: no failsafe)."""

FAILSAFE_DISARM_ACTIONS = (6, 7)
"""Failsafe actions that stop the motors (terminate, disarm) instead of switching mode."""

# ---------------------------------------------------------------------- arming

ARMABLE_SETTLE_S = 3.0
"""How long the preflight's live checks may take to pass: with a data-link-loss failsafe
(NAV_DLL_ACT ≠ 0, as in `firmware_params/`) PX4 says "not armable" until it has heard the
ground station, a second or two after the link comes up (seen on SITL)."""

COM_DISARM_PRFLT_S = 10.0
"""COM_DISARM_PRFLT: armed but not taken off this long, PX4 disarms ("Disarmed by auto
preflight disarming"; ≤ 0 never): arming comes last, just before the climb."""

COM_DISARM_LAND_S = 2.0
"""COM_DISARM_LAND: landed this long, PX4 disarms ("Disarmed by landing"; ≤ 0 never)."""


def auto_disarm_due(since_s: float, timeout_s: float) -> bool:
    """Commander's auto-disarm (COM_DISARM_PRFLT, COM_DISARM_LAND): `since_s` past the event,
    with the timeout enabled (> 0)."""
    return timeout_s > 0 and since_s > timeout_s


# ---------------------------------------------------------------------- take-off

TAKEOFF_HEIGHT_REACHED_M = 0.25
"""PX4 leaves the ground only after its spool-up and take-off ramp (MPC_SPOOLUP_TIME,
MPC_TKO_RAMP_T; `src/modules/mc_pos_control/Takeoff/Takeoff.cpp`), so a vehicle can be
seconds behind the climb's profile (7 s behind on a loaded SITL machine). The lift starts
once every vehicle is this close to its take-off formation height. Height only: across, a
taut cable holds a vehicle whose estimate is off (GPS: 0.4 m per axis) short of its point,
and a gate on the whole position waited 12–16 s for that."""

# ---------------------------------------------------------------------- position control

MPC_ACC_HOR_MAX_MPS2 = 3.0
"""MPC_ACC_HOR_MAX (`src/modules/mc_pos_control/`), PX4's default and the fleet's: the
kinematic acceleration feed-forward sent is clipped to it."""

# ---------------------------------------------------------------------- landing

LNDMC_Z_VEL_MAX_MPS = 0.25
"""LNDMC_Z_VEL_MAX (`src/modules/land_detector/land_detector_params_mc.c`): the land
detector's vertical speed threshold."""

LNDMC_TRIG_TIME_S = 1.0
"""LNDMC_TRIG_TIME: the land detector's time through its three stages."""

LAND_DESCENT_FACTOR = 1.1
"""`MulticopterLandDetector.cpp`: ground contact counts only while the commanded vertical
speed is at least this × LNDMC_Z_VEL_MAX (:func:`descent_commanded`)."""

LAND_HYSTERESIS_FACTOR = 3.0
"""The land detector triples its hysteresis while a distance sensor sees the ground (SIH's
does): landed after 3 × LNDMC_TRIG_TIME of commanded descent on the ground."""


def descent_commanded(
    vz_setpoint_mps: float, lndmc_z_vel_max_mps: float = LNDMC_Z_VEL_MAX_MPS
) -> bool:
    """Whether a setpoint's down speed lets the land detector take ground contact: a position
    below the ground at vz = 0 leaves the vehicle armed there for ever (seen on SITL). The
    descent therefore goes on commanding its speed on the ground until each vehicle is
    disarmed (`mission/profiles.py`)."""
    return vz_setpoint_mps >= LAND_DESCENT_FACTOR * lndmc_z_vel_max_mps


def landing_detected_after_s(lndmc_trig_time_s: float = LNDMC_TRIG_TIME_S) -> float:
    """Commanded descent on the ground this long before "Landing detected"."""
    return LAND_HYSTERESIS_FACTOR * lndmc_trig_time_s


GROUND_PUSH_M = 0.5
"""How far below each vehicle's ground, and below its own height estimate once at that floor,
the descent's position setpoints go. With the thrust low on the ground, a SIH vehicle's
estimate sinks below the ground; a floor above the estimate made PX4 climb back toward it,
and land detection never came (`docs/DECISIONS.md`, 2026-12-15, the descent)."""

# ---------------------------------------------------------------------- battery

NO_CURRENT_SENSOR_A = -1.0
"""The battery current PX4 reports without a current sensor (SIH does): not power flowing
back. The report and the TUI say power was not measured (:func:`battery_current_measured`)."""


def battery_current_measured(current_a: float) -> bool:
    """Whether a reported battery current is a measurement (finite, not negative)."""
    return math.isfinite(current_a) and current_a >= 0.0


def battery_below(remaining_frac: float, threshold_frac: float) -> bool:
    """PX4's battery warning (`src/lib/battery/battery.cpp`): remaining below BAT_LOW_THR,
    BAT_CRIT_THR, BAT_EMERGEN_THR; PX4 refuses to arm below BAT_CRIT_THR. The ground station's
    monitor fires SAFETY for all four at `limits.battery_critical_frac` (= BAT_CRIT_THR in the
    fleet's files) by the same comparison, with COM_LOW_BAT_ACT 0: PX4 only warns."""
    return remaining_frac < threshold_frac


def low_battery_mode(com_low_bat_act: int, level: int) -> str | None:
    """COM_LOW_BAT_ACT's mode at warning `level` (1 low, 2 critical, 3 emergency): None to
    only warn (action 0, or the low level); 1 RTL; 2 Land; 3 RTL when critical, Land when
    emergency."""
    if com_low_bat_act == 0 or level <= 1:
        return None
    return "RTL" if com_low_bat_act == 1 or (com_low_bat_act == 3 and level == 2) else "LAND"


# ---------------------------------------------------------------------- links


def heartbeat_is_vehicle(mav_type: int, autopilot: int) -> bool:
    """A PX4 link forwards every system it hears (`mavlink start -f`: its GCS and API links),
    so a vehicle's port carries other systems' heartbeats too: a ground station's, or a
    simulator's or companion's (autopilot MAV_AUTOPILOT_INVALID), none of them a vehicle."""
    return mav_type != mavlink.MAV_TYPE_GCS and autopilot != mavlink.MAV_AUTOPILOT_INVALID


LINKS_FORWARD = True
"""PX4's GCS and API links forward other systems' messages (`mavlink start -f`); the mock's
vehicle links do too. SIH's display link does not: a simulator that reads the vehicles is
never seen on the fleet's links."""

UNSIGNED_ACCEPTED = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
        mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
        mavlink.MAVLINK_MSG_ID_COLLISION,
    }
)
"""With a signing key set, PX4 still takes these unsigned (`docs/en/mavlink/
message_signing.md`); every other unsigned frame is dropped, and SETUP_SIGNING is refused
while armed."""

# ---------------------------------------------------------------------- SITL instances

SITL_API_SEND_PORT = 14540
"""PX4 SITL instance i's API/offboard link sends to 14540 + i (`px4-rc.mavlink`): the ground
station listens there."""

SITL_API_LISTEN_PORT = 14580
"""… and listens on 14580 + i."""

SITL_GCS_LISTEN_PORT = 18570
"""Its GCS link listens on 18570 + i and sends to :data:`SITL_GCS_SEND_PORT`."""

SITL_GCS_SEND_PORT = 14550
"""Where every instance's GCS link sends."""


def sitl_system_id(instance: int) -> int:
    """MAV_SYS_ID of SITL instance i, set by the startup script at every boot: i + 1."""
    return instance + 1


# ---------------------------------------------------------------------- SITL settings

SIMULATOR_PARAMS: dict[str, float | int] = {"SIM_BAT_MIN_PCT": 80}
"""Settings of the simulator itself (no firmware file holds them), set at boot: SIH's battery
drains to SIM_BAT_MIN_PCT within a minute, and PX4's default 50 % would sit exactly on the
preflight's battery reserve."""

SIH_PARAMS: dict[str, float | int] = {"EKF2_ACC_NOISE": 1.0, "EKF2_GYR_NOISE": 0.09}
"""Boot settings on SIH: EKF2 told how noisy SIH's IMU is. SIH adds white noise to every IMU
sample while the motors thrust (`sih.cpp`, `reconstruct_sensors_signals`: 0.5/1.7/1.4 m/s²
and 0.14/0.07/0.03 rad/s, x/y/z), against EKF2's defaults of 0.35 m/s² and 0.015 rad/s; set
here near the largest allowed (1.0 and 0.1). On the defaults EKF2's tilt erred 0.5–1.4° (std)
against SIH's truth and each vehicle's own position hold wandered 0.09–0.21 m (std); the
figures: `docs/DECISIONS.md`, 2026-12-21, "SIH's IMU noise"."""

NAVIGATION_PARAMS: dict[str, dict[str, float | int]] = {
    "mocap": {
        "EKF2_EV_CTRL": 15,
        "EKF2_HGT_REF": 3,
        "EKF2_GPS_CTRL": 0,
        "EKF2_MAG_TYPE": 5,
        "EKF2_BARO_CTRL": 0,
        "EKF2_RNG_CTRL": 0,
        "EKF2_EVP_NOISE": 0.02,
        "EKF2_EVA_NOISE": 0.02,
        "EKF2_EV_DELAY": 20,
    },
    "gps": {},
}
"""How a SITL vehicle knows where it is (EKF2), set at boot. `mocap`: EKF2 fuses the vision
poses the virtual payload sends (position, height, yaw; no GPS, no magnetometer), so every
vehicle's local frame is the payload's, as under the hardware fleet's motion capture, tuned
as a motion-capture setup is: the poses are SIH's truth to 1e-7° (about 1 cm), so 2 cm and
0.02 rad of noise instead of PX4's 10 cm and 0.1 rad, and they arrive about 20 ms old (SIH's
50 Hz display stream, then the relay). On PX4's defaults the estimates lagged the truth by up
to 0.3 m in a move (0.11–0.14 m rms east), and the vehicles, which hold their estimates,
carried that error into the payload. `gps`: PX4's own GPS, baro and magnetometer, each EKF
starting its frame at its first fix (GPS_GLOBAL_ORIGIN; `fleet/frames.py` carries the
vehicles across)."""

MULTILIFT_PARAMS: dict[str, float | int] = {"SIM_BAT_ENABLE": 0, "COM_FLTT_LOW_ACT": 0}
"""Boot settings on the multilift physics: no battery simulator (the simulator's battery
model reports through BATTERY_STATUS, as a power module would); no low-flight-time action:
PX4's MAVLink receiver drops BATTERY_STATUS.time_remaining, so an external battery reads 0 s
left and PX4 would Return right after take-off (observed: "Failsafe activated", RTL)."""

MULTILIFT_MOCAP_PARAMS: dict[str, float | int] = {"EKF2_EV_DELAY": 0}
"""Motion-capture poses on the multilift physics arrive in lockstep with the IMU (PX4 stamps
them on arrival): no delay."""

MULTILIFT_GPS_PARAMS: dict[str, float | int] = {"EKF2_GPS_CTRL": 5}
"""GPS on the multilift physics: heights from the barometer alone (EKF2_GPS_CTRL 5: GPS
latitude/longitude and velocity, no GPS altitude), as the fleet takes them from the ground
(`frames.heights = "ground"`). Fusing the simulated receiver's altitude, whose error wanders
by 0.3–0.5 m in half a minute, took the four EKFs' heights 0.05–0.49 m (mean) off the truth
in the hardware mission: the payload lifted 0.06 m of the 0.5 m asked."""

//! The MAVLink messages the bridge and the vehicle build, in one place so
//! the interoperability tests check exactly what flies.

use crate::autopilot::Autopilot;
use crate::dialect::{
    EkfStatusFlags, MavAutopilot, MavCmd, MavFrame, MavLandedState, MavMessage, MavModeFlag,
    MavResult, MavSeverity, MavState, MavType, MavVtolState, PositionTargetTypemask,
    COMMAND_ACK_DATA, COMMAND_LONG_DATA, EKF_STATUS_REPORT_DATA, EXTENDED_SYS_STATE_DATA,
    HEARTBEAT_DATA, HOME_POSITION_DATA, NAMED_VALUE_FLOAT_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
    STATUSTEXT_DATA,
};

/// `type_mask` of a position-only target: ignore velocity (bits 3-5),
/// acceleration (6-8), yaw (10) and yaw rate (11); `0b1101_1111_1000`.
pub const TYPE_MASK_POSITION: u16 = 0x0DF8;

/// `type_mask` of a position target with velocity feed-forward: ignore
/// acceleration (bits 6-8), yaw (10) and yaw rate (11); `0b1101_1100_0000`.
pub const TYPE_MASK_POSITION_VELOCITY: u16 = 0x0DC0;

/// The EKF flags ArduPilot reports once it navigates on GPS: attitude,
/// horizontal and vertical velocity, relative and absolute horizontal
/// position, absolute vertical position, and the predicted positions.
pub const EKF_READY: u16 = 0x0001 | 0x0002 | 0x0004 | 0x0008 | 0x0010 | 0x0020 | 0x0100 | 0x0200;

/// `LOCAL_POSITION_NED` message id.
pub const ID_LOCAL_POSITION_NED: u32 = 32;
/// `GLOBAL_POSITION_INT` message id.
pub const ID_GLOBAL_POSITION_INT: u32 = 33;
/// `HOME_POSITION` message id.
pub const ID_HOME_POSITION: u32 = 242;

/// The name of the `P_U` value (at most 10 characters).
pub const WPT_POWER_NAME: &str = "wpt_pwr";

/// The ground station's / companion's HEARTBEAT: `MAV_TYPE_GCS`,
/// `MAV_AUTOPILOT_INVALID`, active.
pub fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// A quadrotor's HEARTBEAT with its flavour's base and custom mode.
pub fn vehicle_heartbeat(ap: Autopilot, custom_mode: u32, armed: bool, flying: bool) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED;
    if ap.is_mission_mode(custom_mode) {
        base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
    }
    if armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: ap.mav_autopilot(),
        base_mode: base,
        system_status: if flying {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

/// A COMMAND_LONG to `target` (system, component).
pub fn command(target: (u8, u8), cmd: MavCmd, p: [f32; 7], confirmation: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command: cmd,
        target_system: target.0,
        target_component: target.1,
        confirmation,
    })
}

/// A COMMAND_ACK.
pub fn ack(cmd: MavCmd, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: cmd,
        result,
    })
}

/// An absolute position-only target in `MAV_FRAME_LOCAL_NED`
/// (`type_mask` [`TYPE_MASK_POSITION`]), never an offset frame: re-sending
/// it any number of times commands the same point.
pub fn position_target(target: (u8, u8), time_boot_ms: u32, ned: [f32; 3]) -> MavMessage {
    local_ned_target(target, time_boot_ms, ned, [0.0; 3], TYPE_MASK_POSITION)
}

/// An absolute target in `MAV_FRAME_LOCAL_NED` with a velocity
/// feed-forward `vel` (NED, m/s; `type_mask` [`TYPE_MASK_POSITION_VELOCITY`]).
pub fn position_velocity_target(
    target: (u8, u8),
    time_boot_ms: u32,
    ned: [f32; 3],
    vel: [f32; 3],
) -> MavMessage {
    local_ned_target(target, time_boot_ms, ned, vel, TYPE_MASK_POSITION_VELOCITY)
}

/// `SET_POSITION_TARGET_LOCAL_NED` in `MAV_FRAME_LOCAL_NED`, no
/// acceleration or yaw.
fn local_ned_target(
    target: (u8, u8),
    time_boot_ms: u32,
    ned: [f32; 3],
    vel: [f32; 3],
    type_mask: u16,
) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: ned[0],
        y: ned[1],
        z: ned[2],
        vx: vel[0],
        vy: vel[1],
        vz: vel[2],
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: 0.0,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_retain(type_mask),
        target_system: target.0,
        target_component: target.1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

/// `HOME_POSITION` with home's local NED position `ned` (north, east,
/// down, m) and its global position (degrees, m above mean sea level).
pub fn home_position(ned: [f32; 3], lat_deg: f64, lon_deg: f64, alt_m: f64) -> MavMessage {
    MavMessage::HOME_POSITION(HOME_POSITION_DATA {
        latitude: (lat_deg * 1e7).round() as i32,
        longitude: (lon_deg * 1e7).round() as i32,
        altitude: (alt_m * 1000.0).round() as i32,
        x: ned[0],
        y: ned[1],
        z: ned[2],
        q: [1.0, 0.0, 0.0, 0.0],
        approach_x: 0.0,
        approach_y: 0.0,
        approach_z: 0.0,
    })
}

/// `STATUSTEXT` (at most 50 characters; longer text is cut).
pub fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    let cut: String = text.chars().take(50).collect();
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: cut.as_str().into(),
    })
}

/// The text of a STATUSTEXT, up to its first NUL (invalid UTF-8 replaced).
pub fn statustext_text(d: &STATUSTEXT_DATA) -> String {
    String::from_utf8_lossy(until_nul(&d.text[..])).into_owned()
}

/// `EKF_STATUS_REPORT` with `flags` ([`EKF_READY`] once navigating).
pub fn ekf_status(flags: u16) -> MavMessage {
    MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA {
        velocity_variance: 0.05,
        pos_horiz_variance: 0.05,
        pos_vert_variance: 0.05,
        compass_variance: 0.05,
        terrain_alt_variance: 0.0,
        flags: EkfStatusFlags::from_bits_retain(flags),
    })
}

/// `EXTENDED_SYS_STATE` of a multicopter in `landed` state.
pub fn extended_sys_state(landed: MavLandedState) -> MavMessage {
    MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
        vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
        landed_state: landed,
    })
}

/// `NAMED_VALUE_FLOAT "wpt_pwr"`: the UAV's transmit power `P_U`, W.
pub fn wpt_power(time_boot_ms: u32, p_u_w: f32) -> MavMessage {
    MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
        time_boot_ms,
        value: p_u_w,
        name: WPT_POWER_NAME.into(),
    })
}

/// `heartbeat` framed as MAVLink 2 from `ids` with its MAV_TYPE byte set to
/// 200, which names no type, and the CRC made valid again: a frame that
/// passes framing and fails decoding (line-noise injection and its tests).
/// Empty if `heartbeat` is not a HEARTBEAT.
pub fn undecodable_frame(ids: (u8, u8), heartbeat: &MavMessage) -> Vec<u8> {
    /// MAV_TYPE's offset: STX, 9 header bytes, then `custom_mode` (4).
    const TYPE_AT: usize = 14;
    /// HEARTBEAT's CRC_EXTRA.
    const EXTRA: u8 = 50;
    let MavMessage::HEARTBEAT(_) = heartbeat else {
        return Vec::new();
    };
    let h = mavlink::MavHeader {
        system_id: ids.0.into(),
        component_id: ids.1,
        sequence: 0,
    };
    let mut f = Vec::new();
    if mavlink::write_v2_msg(&mut f, h, heartbeat).is_err() || f.len() < TYPE_AT + 3 {
        return Vec::new();
    }
    f[TYPE_AT] = 200;
    let n = f.len();
    let crc = mavlink::calculate_crc(&f[1..n - 2], EXTRA);
    f[n - 2..].copy_from_slice(&crc.to_le_bytes());
    f
}

/// The name of a NAMED_VALUE_FLOAT, up to its first NUL.
pub fn value_name(d: &NAMED_VALUE_FLOAT_DATA) -> &str {
    core::str::from_utf8(until_nul(&d.name[..])).unwrap_or("")
}

/// A MAVLink char array up to its first NUL (all of it when full).
fn until_nul(bytes: &[u8]) -> &[u8] {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    &bytes[..end]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_mask_ignores_everything_but_position() {
        let m = PositionTargetTypemask::from_bits_retain(TYPE_MASK_POSITION);
        for f in [
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
        ] {
            assert!(m.contains(f));
        }
        for f in [
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_FORCE_SET,
        ] {
            assert!(!m.contains(f));
        }
    }

    #[test]
    fn named_value_name_round_trips() {
        let MavMessage::NAMED_VALUE_FLOAT(d) = wpt_power(5, 3.5) else {
            unreachable!()
        };
        assert_eq!(value_name(&d), "wpt_pwr");
        assert_eq!(d.value, 3.5);
    }
}

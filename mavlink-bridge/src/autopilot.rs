//! ArduPilot Copter and PX4 conventions: mode numbers, how `DO_SET_MODE`
//! carries them, and which modes the mission may fly in.
//!
//! - ArduPilot Copter: `custom_mode` is the flight-mode number (STABILIZE 0,
//!   AUTO 3, GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17); `MAV_CMD_DO_SET_MODE` has
//!   `param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`, `param2 = custom_mode`.
//!   Position targets are obeyed in GUIDED only.
//! - PX4: `custom_mode = main_mode << 16 | sub_mode << 24` (`px4_custom_mode.h`):
//!   main POSCTL 3, AUTO 4 (sub LOITER 3, RTL 5, LAND 6), OFFBOARD 6;
//!   `DO_SET_MODE` has `param1 = 1`, `param2 = main`, `param3 = sub`.
//!   OFFBOARD is entered only while setpoints already stream, and left when
//!   they stop.

use core::fmt;
use core::str::FromStr;

use crate::dialect::MavAutopilot;

/// Which autopilot's conventions to follow.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Autopilot {
    /// ArduPilot Copter, GUIDED mode.
    ArduPilot,
    /// PX4, OFFBOARD mode.
    Px4,
}

/// ArduPilot Copter flight modes used here.
pub mod copter {
    /// STABILIZE: manual.
    pub const STABILIZE: u32 = 0;
    /// AUTO: mission.
    pub const AUTO: u32 = 3;
    /// GUIDED: external position targets.
    pub const GUIDED: u32 = 4;
    /// LOITER: GPS hold, pilot sticks.
    pub const LOITER: u32 = 5;
    /// RTL: return to launch, then land.
    pub const RTL: u32 = 6;
    /// LAND: land in place.
    pub const LAND: u32 = 9;
    /// BRAKE: stop as fast as possible and hold position and altitude; no
    /// pilot input.
    pub const BRAKE: u32 = 17;
}

/// PX4 modes used here, as `custom_mode` values.
pub mod px4 {
    /// `custom_mode` of a main and sub mode.
    pub const fn mode(main: u32, sub: u32) -> u32 {
        (main << 16) | (sub << 24)
    }
    /// Main mode of a `custom_mode`.
    pub const fn main(custom: u32) -> u32 {
        (custom >> 16) & 0xFF
    }
    /// Sub mode of a `custom_mode`.
    pub const fn sub(custom: u32) -> u32 {
        custom >> 24
    }
    /// POSCTL: position control, pilot sticks.
    pub const POSCTL: u32 = mode(3, 0);
    /// AUTO.LOITER: hold.
    pub const LOITER: u32 = mode(4, 3);
    /// AUTO.RTL.
    pub const RTL: u32 = mode(4, 5);
    /// AUTO.LAND.
    pub const LAND: u32 = mode(4, 6);
    /// OFFBOARD: external setpoints (main mode 6).
    pub const OFFBOARD: u32 = mode(6, 0);
}

impl Autopilot {
    /// The mode the mission flies in: GUIDED (4) or OFFBOARD (6 << 16).
    pub const fn mission_mode(self) -> u32 {
        match self {
            Autopilot::ArduPilot => copter::GUIDED,
            Autopilot::Px4 => px4::OFFBOARD,
        }
    }

    /// True when `custom_mode` accepts our position targets.
    pub const fn is_mission_mode(self, custom_mode: u32) -> bool {
        match self {
            Autopilot::ArduPilot => custom_mode == copter::GUIDED,
            Autopilot::Px4 => px4::main(custom_mode) == 6,
        }
    }

    /// The mode that holds position and altitude with no pilot on the
    /// sticks: ArduPilot BRAKE, PX4 AUTO.LOITER. (ArduCopter's LOITER is not
    /// one: its climb rate follows the throttle stick, and with no pilot, or
    /// the stick low, it sinks at `PILOT_SPEED_DN` and lands.)
    pub const fn hold_mode(self) -> u32 {
        match self {
            Autopilot::ArduPilot => copter::BRAKE,
            Autopilot::Px4 => px4::LOITER,
        }
    }

    /// The mode a pilot takes over in: ArduPilot LOITER, PX4 AUTO.LOITER.
    pub const fn pilot_mode(self) -> u32 {
        match self {
            Autopilot::ArduPilot => copter::LOITER,
            Autopilot::Px4 => px4::LOITER,
        }
    }

    /// Return-to-launch.
    pub const fn rtl_mode(self) -> u32 {
        match self {
            Autopilot::ArduPilot => copter::RTL,
            Autopilot::Px4 => px4::RTL,
        }
    }

    /// Land in place.
    pub const fn land_mode(self) -> u32 {
        match self {
            Autopilot::ArduPilot => copter::LAND,
            Autopilot::Px4 => px4::LAND,
        }
    }

    /// The `autopilot` field of this autopilot's HEARTBEAT.
    pub const fn mav_autopilot(self) -> MavAutopilot {
        match self {
            Autopilot::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            Autopilot::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
        }
    }

    /// `param1..param3` of `MAV_CMD_DO_SET_MODE` selecting `custom_mode`.
    pub const fn set_mode_params(self, custom_mode: u32) -> [f32; 3] {
        match self {
            Autopilot::ArduPilot => [1.0, custom_mode as f32, 0.0],
            Autopilot::Px4 => [
                1.0,
                px4::main(custom_mode) as f32,
                px4::sub(custom_mode) as f32,
            ],
        }
    }

    /// The `custom_mode` a `DO_SET_MODE` asks for, or `None` when `param1`
    /// lacks `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED` or a value is not a small
    /// non-negative integer.
    pub fn decode_set_mode(self, p1: f32, p2: f32, p3: f32) -> Option<u32> {
        let int = |p: f32| {
            (p.is_finite() && (0.0..=255.0).contains(&p) && p.fract() == 0.0).then_some(p as u32)
        };
        if int(p1)? & 1 == 0 {
            return None;
        }
        match self {
            Autopilot::ArduPilot => Some(int(p2)?),
            Autopilot::Px4 => Some(px4::mode(int(p2)?, int(p3)?)),
        }
    }

    /// A short name for logs.
    pub fn mode_name(self, custom_mode: u32) -> String {
        let known = match (self, custom_mode) {
            (Autopilot::ArduPilot, copter::STABILIZE) => "STABILIZE",
            (Autopilot::ArduPilot, copter::AUTO) => "AUTO",
            (Autopilot::ArduPilot, copter::GUIDED) => "GUIDED",
            (Autopilot::ArduPilot, copter::LOITER) => "LOITER",
            (Autopilot::ArduPilot, copter::RTL) => "RTL",
            (Autopilot::ArduPilot, copter::LAND) => "LAND",
            (Autopilot::ArduPilot, copter::BRAKE) => "BRAKE",
            (Autopilot::Px4, px4::POSCTL) => "POSCTL",
            (Autopilot::Px4, px4::LOITER) => "AUTO.LOITER",
            (Autopilot::Px4, px4::RTL) => "AUTO.RTL",
            (Autopilot::Px4, px4::LAND) => "AUTO.LAND",
            (Autopilot::Px4, px4::OFFBOARD) => "OFFBOARD",
            _ => "",
        };
        if known.is_empty() {
            format!("mode {custom_mode:#x}")
        } else {
            known.to_string()
        }
    }
}

impl fmt::Display for Autopilot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Autopilot::ArduPilot => "ardupilot",
            Autopilot::Px4 => "px4",
        })
    }
}

/// An autopilot name that is neither `ardupilot` nor `px4`.
#[derive(Debug, thiserror::Error)]
#[error("unknown autopilot `{0}`: expected `ardupilot` or `px4`")]
pub struct UnknownAutopilot(pub String);

impl FromStr for Autopilot {
    type Err = UnknownAutopilot;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "ardupilot" | "arducopter" | "apm" => Ok(Autopilot::ArduPilot),
            "px4" => Ok(Autopilot::Px4),
            _ => Err(UnknownAutopilot(s.to_string())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_numbers_follow_the_autopilots() {
        assert_eq!(Autopilot::ArduPilot.mission_mode(), 4);
        assert_eq!(Autopilot::Px4.mission_mode(), 6 << 16);
        assert_eq!(px4::RTL, (4 << 16) | (5 << 24));
        assert!(Autopilot::Px4.is_mission_mode(px4::OFFBOARD));
        assert!(!Autopilot::Px4.is_mission_mode(px4::LOITER));
        assert!(!Autopilot::ArduPilot.is_mission_mode(copter::LOITER));
    }

    #[test]
    fn set_mode_round_trips() {
        for ap in [Autopilot::ArduPilot, Autopilot::Px4] {
            for m in [
                ap.mission_mode(),
                ap.hold_mode(),
                ap.pilot_mode(),
                ap.rtl_mode(),
                ap.land_mode(),
            ] {
                let [a, b, c] = ap.set_mode_params(m);
                assert_eq!(ap.decode_set_mode(a, b, c), Some(m), "{ap} {m:#x}");
            }
        }
        assert_eq!(
            Autopilot::Px4.set_mode_params(px4::OFFBOARD),
            [1.0, 6.0, 0.0]
        );
        assert_eq!(Autopilot::ArduPilot.decode_set_mode(0.0, 4.0, 0.0), None);
        assert_eq!(
            Autopilot::ArduPilot.decode_set_mode(1.0, f32::NAN, 0.0),
            None
        );
        assert_eq!(Autopilot::ArduPilot.decode_set_mode(1.0, 4.5, 0.0), None);
    }

    #[test]
    fn parses_names() {
        assert_eq!(
            "ArduPilot".parse::<Autopilot>().unwrap(),
            Autopilot::ArduPilot
        );
        assert_eq!("px4".parse::<Autopilot>().unwrap(), Autopilot::Px4);
        assert!("inav".parse::<Autopilot>().is_err());
    }
}

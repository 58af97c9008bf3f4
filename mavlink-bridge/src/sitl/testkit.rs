//! What the vehicle's unit tests share: vehicles in a known state and
//! command builders.

use super::*;

// ArduCopter as measured against a real ArduPilot SITL (issues: take-off
// to holding 50 m in 26.9 s, RTL to disarmed 77-81 s from up to 177 m,
// within 25 %; at each slot's end 4.4 m behind 3.5 m steps and 26.4 m
// behind 8 m steps without the feed-forward, within 15 %).

/// The physics step of the tests, s.
pub(super) const DT: f32 = 1.0 / 200.0;

pub(super) fn guided_airborne(alt: f32) -> Sitl {
    guided_airborne_in(SitlConfig::agile(Autopilot::ArduPilot), alt)
}

pub(super) fn guided_airborne_in(cfg: SitlConfig, alt: f32) -> Sitl {
    let mut s = Sitl::new(cfg).unwrap();
    s.armed = true;
    s.mode = copter::GUIDED;
    s.pos = [0.0, 0.0, -alt];
    s.target = Some(s.pos);
    s
}

pub(super) fn copter() -> SitlConfig {
    SitlConfig {
        ready_delay_s: 0.0,
        ..SitlConfig::default()
    }
}

pub(super) fn cmd(command: MavCmd, p1: f32, p2: f32, p7: f32) -> COMMAND_LONG_DATA {
    COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: p7,
        command,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    }
}

pub(super) fn within(x: f64, want: f64, frac: f64) -> bool {
    (x - want).abs() <= frac * want
}

//! The model's area frame against the vehicle's local NED frame.
//!
//! The area (`docs/model.md` "System model") is `[0, w] x [0, h]` in metres.
//! The vehicle's `MAV_FRAME_LOCAL_NED` has its origin where the EKF started
//! (ArduPilot: the EKF origin, set at the first GPS fix), `x` north, `y` east
//! and `z` down. Home (where the vehicle armed and takes off, what
//! `HOME_POSITION` reports) is usually that origin, but not always: ArduPilot
//! moves home to where the vehicle is at arming, and the EKF origin stays
//! where GPS first locked, so a vehicle carried a few metres after boot has
//! home at, say, NED `(12, -5, 0.4)`. The area is placed against home, and
//! home against the local origin. Two settings place the area on the ground:
//!
//! - `origin`: the area point of the NED origin (`--origin X,Y`), by
//!   default the scenario's UAV start `(100, 100)`, so the UAV takes off
//!   where the episode starts; another origin makes the bridge fly from
//!   home to the start before the first slot;
//! - `heading`: how far the area is turned on the ground (`--heading DEG`),
//!   counter-clockwise seen from above: area `+x` points `heading` degrees
//!   north of east and area `+y` `heading` degrees west of north. At 0 (the
//!   default) `+x` is east and `+y` north; at 90, `+x` is north and `+y`
//!   west. Real fields are seldom aligned with north.
//!
//! The map is two rigid motions, both [`nalgebra::Isometry2`]s over
//! east-north vectors: `q = R(heading) (p - origin)` from area point `p` to
//! the east-north offset `q` from home, then the translation by home's
//! local position `h` (from `HOME_POSITION`, [`AreaFrame::set_home`]; zero
//! until told), so that `(north, east, down) = (h_n + q_n, h_e + q_e, h_d -
//! altitude)`. Its inverse maps a local NED position back into the area.
//! The geofence clamps in area coordinates, so it holds whatever the
//! heading and wherever home is.

use aerocharge_core::Scenario;
use nalgebra::{Isometry2, Point2, Translation2, UnitComplex, Vector2};

/// The area, where its NED origin lies and how it is turned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AreaFrame {
    /// Area point of the NED origin `(x, y)`, m.
    pub origin_m: [f32; 2],
    /// Area size `(w, h)`, m.
    pub size_m: [f32; 2],
    /// Area `+x` against east, degrees counter-clockwise.
    pub heading_deg: f32,
    /// Home in the local NED frame `(north, east, down)`, m: the local
    /// position `HOME_POSITION` reports [0, 0, 0].
    pub home_ned: [f32; 3],
    /// Area point to east-north offset from home.
    to_en: Isometry2<f32>,
    /// Area point to local east-north position: home's translation after
    /// `to_en`.
    to_local: Isometry2<f32>,
}

impl AreaFrame {
    /// The scenario's area with the NED origin at its UAV start, not turned.
    pub fn of(sc: &Scenario) -> AreaFrame {
        AreaFrame::with_origin(sc, None)
    }

    /// The scenario's area with the NED origin (the vehicle's home) at area
    /// point `origin_m`, or at the UAV start when `None`; not turned.
    pub fn with_origin(sc: &Scenario, origin_m: Option<[f32; 2]>) -> AreaFrame {
        AreaFrame::new(sc, origin_m, 0.0)
    }

    /// The scenario's area with its NED origin at `origin_m` (the UAV start
    /// when `None`), turned `heading_deg` counter-clockwise from east.
    pub fn new(sc: &Scenario, origin_m: Option<[f32; 2]>, heading_deg: f32) -> AreaFrame {
        let origin = origin_m.unwrap_or(sc.uav_start_m);
        let turn = UnitComplex::new(heading_deg.to_radians());
        // q = R (p - o) = R p + (-R o)
        let shift = turn * Vector2::new(-origin[0], -origin[1]);
        let to_en = Isometry2::from_parts(Translation2::from(shift), turn);
        AreaFrame {
            origin_m: origin,
            size_m: [sc.area_width_m, sc.area_height_m],
            heading_deg,
            home_ned: [0.0; 3],
            to_en,
            to_local: to_en,
        }
    }

    /// Places home at local NED `home_ned` (what `HOME_POSITION` reports as
    /// `x, y, z`), keeping the area where it is against home.
    pub fn set_home(&mut self, home_ned: [f32; 3]) {
        self.home_ned = home_ned;
        let [n, e, _] = home_ned;
        self.to_local = Translation2::new(e, n) * self.to_en;
    }

    /// True when `origin_m` may be the NED origin: inside the area (a
    /// non-finite point is not).
    pub fn valid_origin(sc: &Scenario, origin_m: [f32; 2]) -> bool {
        AreaFrame::of(sc).contains(origin_m, 0.0)
    }

    /// Area `(x, y)` to local NED `(north, east)`.
    pub fn to_ned(&self, p: [f32; 2]) -> [f32; 2] {
        let q = self.to_local * Point2::new(p[0], p[1]);
        [q.y, q.x]
    }

    /// Local NED `(north, east)` to area `(x, y)`.
    pub fn from_ned(&self, north: f32, east: f32) -> [f32; 2] {
        let p = self
            .to_local
            .inverse_transform_point(&Point2::new(east, north));
        [p.x, p.y]
    }

    /// A local NED velocity `(v_north, v_east)` as an area-frame velocity
    /// `(v_x, v_y)`: the frame's turn only, no offset.
    pub fn velocity_from_ned(&self, v_north: f32, v_east: f32) -> [f32; 2] {
        let v = self
            .to_local
            .inverse_transform_vector(&Vector2::new(v_east, v_north));
        [v.x, v.y]
    }

    /// Local NED `down` of a point `altitude_m` above home: `h_d - altitude`.
    pub fn down(&self, altitude_m: f32) -> f32 {
        self.home_ned[2] - altitude_m
    }

    /// Altitude above home of a local NED `down`: `h_d - down`.
    pub fn altitude(&self, down: f32) -> f32 {
        self.home_ned[2] - down
    }

    /// The geofence: `p` clamped into the area. A non-finite component
    /// becomes the origin's.
    pub fn fence(&self, p: [f32; 2]) -> [f32; 2] {
        let c = |v: f32, hi: f32, fallback: f32| {
            if v.is_finite() {
                v.clamp(0.0, hi)
            } else {
                fallback
            }
        };
        [
            c(p[0], self.size_m[0], self.origin_m[0]),
            c(p[1], self.size_m[1], self.origin_m[1]),
        ]
    }

    /// True when `p` lies in the area (with `tol_m` of slack).
    pub fn contains(&self, p: [f32; 2], tol_m: f32) -> bool {
        p[0] >= -tol_m
            && p[1] >= -tol_m
            && p[0] <= self.size_m[0] + tol_m
            && p[1] <= self.size_m[1] + tol_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn origin_maps_to_zero_and_axes_swap() {
        let f = AreaFrame::of(&Scenario::default());
        assert_eq!(f.to_ned([100.0, 100.0]), [0.0, 0.0]);
        // 30 m east, 10 m north of the start
        assert_eq!(f.to_ned([130.0, 110.0]), [10.0, 30.0]);
        assert_eq!(f.from_ned(10.0, 30.0), [130.0, 110.0]);
        // 2 m/s north, 5 m/s east: (5, 2) m/s in the area, home anywhere
        let mut g = f;
        g.set_home([7.0, -3.0, 0.0]);
        assert_eq!(g.velocity_from_ned(2.0, 5.0), [5.0, 2.0]);
        assert_eq!(f.fence([-5.0, 900.0]), [0.0, 400.0]);
        assert_eq!(f.fence([f32::NAN, 3.0]), [100.0, 3.0]);
        let sc = Scenario::default();
        assert!(AreaFrame::valid_origin(&sc, [60.0, 80.0]));
        assert!(!AreaFrame::valid_origin(&sc, [500.0, 10.0]));
        assert!(!AreaFrame::valid_origin(&sc, [f32::NAN, 10.0]));
        assert_eq!(
            AreaFrame::with_origin(&sc, Some([60.0, 80.0])).to_ned([100.0, 100.0]),
            [20.0, 40.0]
        );
    }

    #[test]
    fn a_90_degree_heading_maps_area_x_to_north() {
        let f = AreaFrame::new(&Scenario::default(), None, 90.0);
        let near =
            |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).abs() < 1e-4 && (a[1] - b[1]).abs() < 1e-4;
        // 10 m along area +x: 10 m north; 10 m along area +y: 10 m west
        assert!(near(f.velocity_from_ned(10.0, 0.0), [10.0, 0.0]));
        assert!(near(f.velocity_from_ned(0.0, -10.0), [0.0, 10.0]));
        assert!(
            near(f.to_ned([110.0, 100.0]), [10.0, 0.0]),
            "{:?}",
            f.to_ned([110.0, 100.0])
        );
        assert!(near(f.to_ned([100.0, 110.0]), [0.0, -10.0]));
        assert!(near(f.from_ned(10.0, 0.0), [110.0, 100.0]));
        // 37 degrees: +x is 37 degrees north of east
        let f = AreaFrame::new(&Scenario::default(), None, 37.0);
        let [n, e] = f.to_ned([110.0, 100.0]);
        assert!((n.atan2(e).to_degrees() - 37.0).abs() < 1e-3);
        assert!(
            (n.hypot(e) - 10.0).abs() < 1e-4,
            "a rigid motion keeps lengths"
        );
    }

    #[test]
    fn home_off_the_local_origin_shifts_ned_not_the_area() {
        // home 12 m north, 5 m west of the EKF origin and 0.4 m below it
        let mut f = AreaFrame::new(&Scenario::default(), None, 0.0);
        f.set_home([12.0, -5.0, 0.4]);
        // the start (home's area point) is home's local position
        assert_eq!(f.to_ned([100.0, 100.0]), [12.0, -5.0]);
        // 30 m east, 10 m north of home
        assert_eq!(f.to_ned([130.0, 110.0]), [22.0, 25.0]);
        assert_eq!(f.from_ned(22.0, 25.0), [130.0, 110.0]);
        // 20 m above home is 19.6 m above the origin
        assert_eq!(f.down(20.0), -19.6);
        assert_eq!(f.altitude(-19.6), 20.0);
        // with a 90 degree heading: area +x is north of home
        let mut g = AreaFrame::new(&Scenario::default(), Some([60.0, 80.0]), 90.0);
        g.set_home([3.0, 4.0, 0.0]);
        let [n, e] = g.to_ned([70.0, 80.0]);
        assert!((n - 13.0).abs() < 1e-4 && (e - 4.0).abs() < 1e-4, "{n} {e}");
        // set_home replaces, it does not add up
        g.set_home([0.0; 3]);
        let [n, e] = g.to_ned([70.0, 80.0]);
        assert!((n - 10.0).abs() < 1e-4 && e.abs() < 1e-4);
    }

    proptest! {
        #[test]
        fn round_trip_with_home_and_fence_holds(
            x in -1e3f32..1e3,
            y in -1e3f32..1e3,
            heading in -360f32..360.0,
            hn in -500f32..500.0,
            he in -500f32..500.0,
            hd in -20f32..20.0,
        ) {
            let mut f = AreaFrame::new(&Scenario::default(), None, heading);
            let before = f.to_ned([x, y]);
            f.set_home([hn, he, hd]);
            let [n, e] = f.to_ned([x, y]);
            // home's offset is a plain translation of local NED
            let tol = 1e-3 * (x.abs().max(y.abs()).max(hn.abs()).max(he.abs()).max(1.0));
            prop_assert!((n - before[0] - hn).abs() <= tol && (e - before[1] - he).abs() <= tol);
            let back = f.from_ned(n, e);
            prop_assert!((back[0] - x).abs() <= tol && (back[1] - y).abs() <= tol);
            prop_assert!((f.altitude(f.down(25.0)) - 25.0).abs() < 1e-4);
            let [fn_, fe] = f.to_ned(f.fence([x, y]));
            prop_assert!(f.contains(f.from_ned(fn_, fe), 0.01));
        }

        #[test]
        fn round_trip_and_fence_holds(
            x in -1e4f32..1e4,
            y in -1e4f32..1e4,
            heading in -360f32..360.0,
            ox in 0f32..400.0,
            oy in 0f32..400.0,
        ) {
            let f = AreaFrame::new(&Scenario::default(), Some([ox, oy]), heading);
            let [n, e] = f.to_ned([x, y]);
            let back = f.from_ned(n, e);
            let tol = 1e-3 * x.abs().max(y.abs()).max(1.0);
            prop_assert!((back[0] - x).abs() <= tol && (back[1] - y).abs() <= tol);
            // lengths from home are kept
            let d_area = (x - ox).hypot(y - oy);
            prop_assert!((n.hypot(e) - d_area).abs() <= tol);
            // the fence holds in the turned frame: a fenced point flown
            // through NED and back is still in the area
            let [fn_, fe] = f.to_ned(f.fence([x, y]));
            prop_assert!(f.contains(f.from_ned(fn_, fe), 0.01));
        }
    }
}

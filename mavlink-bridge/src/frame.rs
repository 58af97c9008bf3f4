//! The model's area frame against the vehicle's local NED frame.
//!
//! The area (`docs/model.md` "System model") is `[0, w] x [0, h]` in metres.
//! The vehicle's `MAV_FRAME_LOCAL_NED` has its origin where the EKF started
//! (the take-off point, "home"), `x` north, `y` east and `z` down. Two
//! settings place the area on the ground:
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
//! The map is the rigid motion `q = R(heading) (p - origin)` from area
//! point `p` to the east-north offset `q` from home, an
//! [`nalgebra::Isometry2`], and `(north, east, down) = (q_n, q_e, -altitude)`.
//! Its inverse maps a NED position back into the area. The geofence clamps
//! in area coordinates, so it holds whatever the heading.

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
    /// Area point to east-north offset from home.
    to_en: Isometry2<f32>,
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
        AreaFrame {
            origin_m: origin,
            size_m: [sc.area_width_m, sc.area_height_m],
            heading_deg,
            to_en: Isometry2::from_parts(Translation2::from(shift), turn),
        }
    }

    /// True when `origin_m` may be the NED origin: inside the area (a
    /// non-finite point is not).
    pub fn valid_origin(sc: &Scenario, origin_m: [f32; 2]) -> bool {
        AreaFrame::of(sc).contains(origin_m, 0.0)
    }

    /// Area `(x, y)` to NED `(north, east)`.
    pub fn to_ned(&self, p: [f32; 2]) -> [f32; 2] {
        let q = self.to_en * Point2::new(p[0], p[1]);
        [q.y, q.x]
    }

    /// NED `(north, east)` to area `(x, y)`.
    pub fn from_ned(&self, north: f32, east: f32) -> [f32; 2] {
        let p = self
            .to_en
            .inverse_transform_point(&Point2::new(east, north));
        [p.x, p.y]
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

    proptest! {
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

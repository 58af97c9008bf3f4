//! The model's area frame against the vehicle's local NED frame.
//!
//! The area (`docs/model.md` "System model") is `[0, w] x [0, h]` with `x` east
//! and `y` north, in metres. The vehicle's `MAV_FRAME_LOCAL_NED` has its
//! origin where the EKF started (the take-off point, "home"), `x` north,
//! `y` east and `z` down. With the NED origin at area point `origin`:
//!
//! `north = y - origin_y`, `east = x - origin_x`, `down = -altitude`.
//!
//! The default origin is the scenario's UAV start `(100, 100)`: the UAV
//! takes off where the episode starts. Another origin (`--origin X,Y`, the
//! home's area coordinates) makes the bridge fly from home to the start
//! before the first slot.

use aerocharge_core::Scenario;

/// The area and where its NED origin lies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AreaFrame {
    /// Area point of the NED origin `(x, y)`, m.
    pub origin_m: [f32; 2],
    /// Area size `(w, h)`, m.
    pub size_m: [f32; 2],
}

impl AreaFrame {
    /// The scenario's area with the NED origin at its UAV start.
    pub fn of(sc: &Scenario) -> AreaFrame {
        AreaFrame::with_origin(sc, None)
    }

    /// The scenario's area with the NED origin (the vehicle's home) at area
    /// point `origin_m`, or at the UAV start when `None`.
    pub fn with_origin(sc: &Scenario, origin_m: Option<[f32; 2]>) -> AreaFrame {
        AreaFrame {
            origin_m: origin_m.unwrap_or(sc.uav_start_m),
            size_m: [sc.area_width_m, sc.area_height_m],
        }
    }

    /// True when `origin_m` may be the NED origin: inside the area (a
    /// non-finite point is not).
    pub fn valid_origin(sc: &Scenario, origin_m: [f32; 2]) -> bool {
        AreaFrame::of(sc).contains(origin_m, 0.0)
    }

    /// Area `(x, y)` to NED `(north, east)`.
    pub fn to_ned(&self, p: [f32; 2]) -> [f32; 2] {
        [p[1] - self.origin_m[1], p[0] - self.origin_m[0]]
    }

    /// NED `(north, east)` to area `(x, y)`.
    pub fn from_ned(&self, north: f32, east: f32) -> [f32; 2] {
        [east + self.origin_m[0], north + self.origin_m[1]]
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

    proptest! {
        #[test]
        fn round_trip_and_fence_holds(x in -1e4f32..1e4, y in -1e4f32..1e4) {
            let f = AreaFrame::of(&Scenario::default());
            let [n, e] = f.to_ned([x, y]);
            let back = f.from_ned(n, e);
            prop_assert!((back[0] - x).abs() <= 1e-3 && (back[1] - y).abs() <= 1e-3);
            prop_assert!(f.contains(f.fence([x, y]), 0.0));
        }
    }
}

//! Scaled time. Every timer of the bridge and of the simulated vehicle runs
//! on a [`Clock`]: `now() = wall seconds since start x scale`. With both
//! sides at the same scale (`--time-scale` = `--speedup`) a 200 s episode
//! flies in 200 / scale wall seconds with every protocol timer (1 Hz
//! heartbeat, 3 s link loss, 10 Hz setpoints, 2 Hz OFFBOARD watchdog) kept
//! in proportion, as in ArduPilot's SITL `--speedup`.

use std::time::{Duration, Instant};

/// A monotonic clock running `scale` times faster than the wall.
#[derive(Clone, Copy, Debug)]
pub struct Clock {
    start: Instant,
    scale: f64,
}

/// Longest single sleep, wall time: keeps loops responsive to stop flags.
const MAX_SLEEP: Duration = Duration::from_millis(20);

impl Clock {
    /// A clock starting now. `scale` must be finite and positive (callers
    /// validate it; a bad value falls back to 1).
    pub fn new(scale: f64) -> Clock {
        let scale = if scale.is_finite() && scale > 0.0 {
            scale
        } else {
            1.0
        };
        Clock {
            start: Instant::now(),
            scale,
        }
    }

    /// Scaled seconds since the start.
    pub fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64() * self.scale
    }

    /// The speed-up factor.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The wall instant of scaled time `t`.
    pub fn instant(&self, t: f64) -> Instant {
        self.start + Duration::from_secs_f64((t / self.scale).max(0.0))
    }

    /// Sleeps towards scaled time `t`, at most [`MAX_SLEEP`] of wall time
    /// and at least a few microseconds (so a busy loop still yields).
    pub fn sleep_towards(&self, t: f64) {
        let wall = ((t - self.now()) / self.scale).clamp(0.0, MAX_SLEEP.as_secs_f64());
        std::thread::sleep(Duration::from_secs_f64(wall).max(Duration::from_micros(50)));
    }
}

/// A periodic timer on a [`Clock`]'s time: `due(now)` is true once per
/// `period`, without drift and without bursts after a stall.
#[derive(Clone, Copy, Debug)]
pub struct Every {
    period: f64,
    next: f64,
}

impl Every {
    /// First due at `start`.
    pub fn new(period: f64, start: f64) -> Every {
        Every {
            period,
            next: start,
        }
    }

    /// True when the period has elapsed; re-arms for the next one.
    pub fn due(&mut self, now: f64) -> bool {
        if now < self.next {
            return false;
        }
        self.next += self.period;
        if self.next <= now {
            // stalled for more than a period: skip the missed ticks
            self.next = now + self.period;
        }
        true
    }

    /// When it is next due.
    pub fn next(&self) -> f64 {
        self.next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_ticks_once_per_period_and_skips_stalls() {
        let mut e = Every::new(0.1, 0.0);
        assert!(e.due(0.0));
        assert!(!e.due(0.05));
        assert!(e.due(0.1));
        assert!(!e.due(0.15));
        // a 1 s stall gives one tick, not ten
        assert!(e.due(1.2));
        assert!(!e.due(1.25));
        assert!(e.due(1.3));
    }

    #[test]
    fn scaled_clock_runs_faster() {
        let c = Clock::new(50.0);
        std::thread::sleep(Duration::from_millis(20));
        let t = c.now();
        assert!((1.0..5.0).contains(&t), "{t}");
        assert_eq!(Clock::new(f64::NAN).scale(), 1.0);
    }
}

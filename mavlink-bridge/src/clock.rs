//! Scaled time. Every timer of the bridge and of the simulated vehicle runs
//! on a [`Clock`]: `now() = wall seconds since start x scale`. With both
//! sides at the same scale (`--time-scale` = `--speedup`) a 200 s episode
//! flies in 200 / scale wall seconds with every protocol timer (1 Hz
//! heartbeat, 3 s link loss, 10 Hz setpoints, 2 Hz OFFBOARD watchdog) kept
//! in proportion, as in ArduPilot's SITL `--speedup`.

use std::cell::Cell;
use std::time::{Duration, Instant};

/// A monotonic clock running `scale` times faster than the wall.
///
/// In simulated time (`scale > 1`) the clock also freezes through host
/// stalls, as lockstep SITL does: when more than [`STALL`] of wall time
/// passes between two readings, only [`STALL`] of it counts. A virtual
/// machine that stops this process for 100 ms would otherwise hand both
/// sides a second of simulated time in which neither could send anything,
/// and the vehicle would see a dead link that never was. In real time
/// (`scale <= 1`) the clock follows the wall exactly.
#[derive(Clone, Debug)]
pub struct Clock {
    scale: f64,
    /// Wall instant and scaled time of the last reading.
    last: Cell<(Instant, f64)>,
    /// Wall time frozen so far.
    frozen: Cell<Duration>,
}

/// Longest single sleep, wall time: keeps loops responsive to stop flags.
const MAX_SLEEP: Duration = Duration::from_millis(20);

/// Wall time between two readings beyond which simulated time freezes.
pub const STALL: Duration = Duration::from_millis(25);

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
            scale,
            last: Cell::new((Instant::now(), 0.0)),
            frozen: Cell::new(Duration::ZERO),
        }
    }

    /// Scaled seconds since the start.
    pub fn now(&self) -> f64 {
        let (then, t) = self.last.get();
        let wall = Instant::now();
        let mut dw = wall.duration_since(then);
        if self.scale > 1.0 && dw > STALL {
            self.frozen.set(self.frozen.get() + (dw - STALL));
            dw = STALL;
        }
        let t = t + dw.as_secs_f64() * self.scale;
        self.last.set((wall, t));
        t
    }

    /// The speed-up factor.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Wall time lost to host stalls so far (always zero in real time).
    pub fn frozen(&self) -> Duration {
        self.frozen.get()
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

    #[test]
    fn simulated_time_freezes_through_a_stall_real_time_does_not() {
        let sim = Clock::new(10.0);
        let real = Clock::new(1.0);
        std::thread::sleep(Duration::from_millis(200));
        let (ts, tr) = (sim.now(), real.now());
        // at most STALL of the 200 ms counts: 0.25 s simulated, not 2 s
        assert!(ts <= 0.26, "{ts}");
        assert!(sim.frozen() >= Duration::from_millis(170));
        assert!(tr >= 0.2 && real.frozen().is_zero(), "{tr}");
    }
}

//! Scaled time. Every timer of the bridge and of the simulated vehicle runs
//! on a [`Clock`]: `now() = wall seconds since start x scale`. With both
//! sides at the same scale (`--time-scale` = `--speedup`) a 200 s episode
//! flies in 200 / scale wall seconds with every protocol timer (1 Hz
//! heartbeat, 3 s link loss, 10 Hz setpoints, 2 Hz OFFBOARD watchdog) kept
//! in proportion, as in ArduPilot's SITL `--speedup`.

use std::sync::{Arc, Mutex, OnceLock, PoisonError};
use std::time::{Duration, Instant};

/// A monotonic clock running `scale` times faster than the wall.
///
/// In simulated time (`scale > 1`) the clock also freezes through host
/// stalls, as lockstep SITL does: when more than [`STALL`] of wall time
/// passes in which no simulated clock of the process was read, only
/// [`KEPT`] of it counts. A virtual machine that stops this process for
/// 100 ms would otherwise hand both sides a second of simulated time in
/// which neither could send anything, and the vehicle would see a dead
/// link that never was. In real time (`scale <= 1`) the clock follows the
/// wall exactly.
///
/// The stalls are counted once for the whole process ([`TimeBase`]), not
/// per clock: the bridge and the simulated vehicle flown in one process
/// (the SITL tests) keep one time. Counted per clock, a loaded host that
/// held the vehicle's thread off the CPU for 100 ms while the bridge's ran
/// froze the vehicle's clock alone, and every later slot closed 0.75 s
/// (at 10x) apart on the two sides: a CI rehearsal scored the flight 4.6 %
/// off `evaluate` that way, and pinning both threads to one core beside
/// two busier processes gave 5.9 % (1.0 s frozen on the vehicle, 0.07 s
/// on the bridge). A thread held off the CPU alone now finds its clock
/// where the others' are, and catches up.
#[derive(Clone, Debug)]
pub struct Clock {
    scale: f64,
    /// The wall instant of the start.
    start: Instant,
    /// The stall accounting this clock shares, and what it had frozen at
    /// the start.
    base: Arc<TimeBase>,
    frozen_at_start: Duration,
}

/// Where the simulated clocks of a process count host stalls: the wall
/// instant of the newest reading of any of them, and the wall time frozen
/// so far. [`Clock::new`] uses the process's; a test may give clocks a
/// base of their own ([`Clock::on`]).
#[derive(Debug, Default)]
pub struct TimeBase {
    state: Mutex<Option<(Instant, Duration)>>,
}

impl TimeBase {
    /// The process's base, shared by every [`Clock::new`].
    pub fn process() -> Arc<TimeBase> {
        static PROCESS: OnceLock<Arc<TimeBase>> = OnceLock::new();
        PROCESS.get_or_init(Arc::default).clone()
    }

    /// Notes a reading now and returns its wall instant and the wall time
    /// frozen so far: a gap over [`STALL`] since the previous reading, by
    /// any clock on this base, freezes all but [`KEPT`] of it. The instant
    /// is taken under the lock, so readings from several threads are
    /// ordered and every clock stays monotonic.
    fn read(&self) -> (Instant, Duration) {
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        let wall = Instant::now();
        let frozen = match *state {
            None => Duration::ZERO,
            Some((last, frozen)) => {
                let gap = wall.duration_since(last);
                if gap > STALL {
                    frozen + (gap - KEPT)
                } else {
                    frozen
                }
            }
        };
        *state = Some((wall, frozen));
        (wall, frozen)
    }
}

/// Longest single sleep, wall time: keeps loops responsive to stop flags.
const MAX_SLEEP: Duration = Duration::from_millis(20);

/// Wall time without a reading beyond which simulated time freezes.
pub const STALL: Duration = Duration::from_millis(25);

/// Of a stall, the wall time that still counts: about one pass of a busy
/// loop, so that the time both sides wake to is where they left it, not a
/// quarter of a slot on (at 10x) with no message sent in between.
pub const KEPT: Duration = Duration::from_millis(1);

impl Clock {
    /// A clock starting now, on the process's [`TimeBase`]. `scale` must
    /// be finite and positive (callers validate it; a bad value falls back
    /// to 1).
    pub fn new(scale: f64) -> Clock {
        Clock::on(scale, TimeBase::process())
    }

    /// A clock starting now whose stalls are counted on `base`.
    pub fn on(scale: f64, base: Arc<TimeBase>) -> Clock {
        let scale = if scale.is_finite() && scale > 0.0 {
            scale
        } else {
            1.0
        };
        let (start, frozen_at_start) = if scale > 1.0 {
            base.read()
        } else {
            (Instant::now(), Duration::ZERO)
        };
        Clock {
            scale,
            start,
            base,
            frozen_at_start,
        }
    }

    /// Scaled seconds since the start.
    pub fn now(&self) -> f64 {
        let run = if self.scale > 1.0 {
            let (wall, frozen) = self.base.read();
            wall.duration_since(self.start)
                .saturating_sub(frozen - self.frozen_at_start)
        } else {
            self.start.elapsed()
        };
        run.as_secs_f64() * self.scale
    }

    /// The speed-up factor.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Wall time lost to host stalls since the start (always zero in real
    /// time). It counts as a reading.
    pub fn frozen(&self) -> Duration {
        if self.scale > 1.0 {
            self.base.read().1 - self.frozen_at_start
        } else {
            Duration::ZERO
        }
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
        // a base of its own: the process's is read by tests running beside
        let sim = Clock::on(10.0, Arc::default());
        let real = Clock::new(1.0);
        std::thread::sleep(Duration::from_millis(200));
        let (ts, tr) = (sim.now(), real.now());
        // KEPT of the 200 ms counts: 0.01 s simulated, not 2 s
        assert!(ts <= 0.02, "{ts}");
        assert!(sim.frozen() >= Duration::from_millis(195));
        assert!(tr >= 0.2 && real.frozen().is_zero(), "{tr}");
    }

    #[test]
    fn clocks_on_one_base_keep_one_time_through_a_stall() {
        // the bridge and the vehicle: last read 15 ms apart when the whole
        // process stalls. Counted per clock, each kept STALL after its own
        // last reading, and the two drifted 15 ms (0.15 s simulated) apart.
        let base: Arc<TimeBase> = Arc::default();
        let (bridge, vehicle) = (Clock::on(10.0, base.clone()), Clock::on(10.0, base));
        let before = bridge.now() - vehicle.now();
        std::thread::sleep(Duration::from_millis(15));
        let _ = vehicle.now();
        std::thread::sleep(Duration::from_millis(200));
        let after = bridge.now() - vehicle.now();
        assert!((after - before).abs() < 1e-3, "{before} -> {after}");
        assert!(vehicle.frozen() >= Duration::from_millis(195));
    }

    #[test]
    fn a_thread_held_off_alone_finds_the_others_time() {
        // one side's thread off the CPU for 200 ms while the other's runs:
        // the process did not stall, so nothing freezes and the late one
        // reads the time the other reads (per clock, it froze alone and
        // stayed 1.75 s behind for the rest of the flight)
        let base: Arc<TimeBase> = Arc::default();
        let (running, held) = (Clock::on(10.0, base.clone()), Clock::on(10.0, base));
        let reader = std::thread::spawn(move || {
            let until = Instant::now() + Duration::from_millis(200);
            while Instant::now() < until {
                let _ = running.now();
                std::thread::sleep(Duration::from_millis(1));
            }
            running
        });
        std::thread::sleep(Duration::from_millis(200));
        let running = reader.join().unwrap();
        let (r, h) = (running.now(), held.now());
        assert!(
            h >= 1.9 && h - r < 1e-3 && r - h < 0.05,
            "held {h}, running {r}"
        );
    }

    #[test]
    fn every_clock_on_a_base_is_monotonic_across_threads() {
        let base: Arc<TimeBase> = Arc::default();
        let threads: Vec<_> = (0..3)
            .map(|k| {
                let c = Clock::on(20.0, base.clone());
                std::thread::spawn(move || {
                    let mut last = 0.0;
                    for i in 0..2000 {
                        let t = c.now();
                        assert!(t >= last, "{t} < {last}");
                        last = t;
                        if i % (50 + 20 * k) == 0 {
                            std::thread::sleep(Duration::from_millis(30));
                        }
                    }
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
    }
}

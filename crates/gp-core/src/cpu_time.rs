//! CPU clocks of the calling thread and of the process, the project's one way to time work
//! (ch. 6 per-selection times, ch. 8 E4 and the E6 protocol, the examples): wall time
//! overstates the cost on a loaded machine or under nested parallelism, CPU time does not.
//! Re-exported as `ebo_ensemble::cpu_time`.

#[cfg(target_os = "linux")]
#[repr(C)]
struct Timespec {
    sec: i64,
    nsec: i64,
}

#[cfg(target_os = "linux")]
extern "C" {
    fn clock_gettime(clock: i32, tp: *mut Timespec) -> i32;
}

/// CPU seconds used so far by the calling thread (`CLOCK_THREAD_CPUTIME_ID`); `None` where
/// the clock is not available (other systems than Linux, or a failing call).
pub fn thread_cpu_seconds() -> Option<f64> {
    clock_seconds(3)
}

/// CPU seconds used so far by this process, all threads together (`CLOCK_PROCESS_CPUTIME_ID`);
/// `None` where the clock is not available.
pub fn process_cpu_seconds() -> Option<f64> {
    clock_seconds(2)
}

/// Stopwatch on the calling thread's CPU clock, falling back to wall time where that clock is
/// not available, so that a caller always gets a number.
#[derive(Debug, Clone, Copy)]
pub struct ThreadStopwatch {
    cpu: Option<f64>,
    wall: std::time::Instant,
}

impl ThreadStopwatch {
    /// Starts the stopwatch now.
    pub fn start() -> Self {
        Self {
            cpu: thread_cpu_seconds(),
            wall: std::time::Instant::now(),
        }
    }

    /// Thread CPU seconds since [`ThreadStopwatch::start`] (wall seconds without the clock).
    pub fn seconds(&self) -> f64 {
        match (self.cpu, thread_cpu_seconds()) {
            (Some(a), Some(b)) => b - a,
            _ => self.wall.elapsed().as_secs_f64(),
        }
    }
}

/// `clock_gettime(clock)` in seconds (Linux clock ids: 2 process CPU, 3 thread CPU).
fn clock_seconds(clock: i32) -> Option<f64> {
    #[cfg(target_os = "linux")]
    {
        let mut t = Timespec { sec: 0, nsec: 0 };
        // SAFETY: `t` is a valid, writable out-pointer for the duration of the call, and the
        // callers pass only the CPU-time clock ids 2 and 3, which Linux defines.
        let rc = unsafe { clock_gettime(clock, &mut t) };
        (rc == 0).then_some(t.sec as f64 + t.nsec as f64 * 1e-9)
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = clock;
        None
    }
}

#[cfg(test)]
mod tests {
    use super::{process_cpu_seconds, thread_cpu_seconds, ThreadStopwatch};

    #[test]
    #[cfg(target_os = "linux")]
    fn thread_cpu_time_grows_with_work_and_not_with_sleep() {
        let t0 = thread_cpu_seconds().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let t1 = thread_cpu_seconds().unwrap();
        let mut x = 1.0f64;
        for i in 0..20_000_000u64 {
            x = std::hint::black_box(x * 1.000_000_01 + (i & 1) as f64 * 1e-12);
        }
        let t2 = thread_cpu_seconds().unwrap();
        assert!(x.is_finite());
        assert!(t1 >= t0 && t2 > t1, "{t0} {t1} {t2}");
        // Sleeping costs (almost) no CPU; the loop costs some.
        assert!(
            t1 - t0 < (t2 - t1).max(0.01),
            "sleep {} vs work {}",
            t1 - t0,
            t2 - t1
        );
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn process_clock_counts_every_thread() {
        let spin = || {
            let mut x = 1.0f64;
            for i in 0..20_000_000u64 {
                x = std::hint::black_box(x * 1.000_000_01 + (i & 1) as f64 * 1e-12);
            }
            x
        };
        let p0 = process_cpu_seconds().unwrap();
        let watch = ThreadStopwatch::start();
        // Two threads spin; the calling thread only waits for them.
        let (a, b) = std::thread::scope(|s| {
            let a = s.spawn(spin);
            let b = s.spawn(spin);
            (a.join().unwrap(), b.join().unwrap())
        });
        let own = watch.seconds();
        let all = process_cpu_seconds().unwrap() - p0;
        assert!(a.is_finite() && b.is_finite());
        // The waiting thread used (almost) none of the CPU the process used.
        assert!(own < 0.5 * all, "own {own} s, process {all} s");
    }
}

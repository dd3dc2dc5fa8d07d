//! CPU time of the calling thread, for the cost studies of ch. 8 (E4, the E6 protocol): wall
//! time overstates a leaf's cost on a loaded machine or under nested parallelism, thread CPU
//! time does not.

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
    #[cfg(target_os = "linux")]
    {
        let mut t = Timespec { sec: 0, nsec: 0 };
        // SAFETY: `t` is a valid, writable out-pointer for the duration of the call; clock id
        // 3 is CLOCK_THREAD_CPUTIME_ID on Linux.
        let rc = unsafe { clock_gettime(3, &mut t) };
        (rc == 0).then_some(t.sec as f64 + t.nsec as f64 * 1e-9)
    }
    #[cfg(not(target_os = "linux"))]
    {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::thread_cpu_seconds;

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
}

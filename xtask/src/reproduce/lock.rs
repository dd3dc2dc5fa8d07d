//! The lock of a folder of checkpointed runs: one process at a time may run the jobs of a ch. 6
//! job folder `<out>/ch6/<exp>/jobs/<profile>-seed<seed>/` or the runs of a ch. 8 suite's
//! `<out>/ch8/<exp>/checkpoints/`, since two would rewrite each other's checkpoints, logs and
//! reports (and do each other's work twice).
//!
//! The lock is an advisory `flock` (std's [`std::fs::File::try_lock`]) on a file `lock` in the
//! folder, which also records the holder's pid, hostname and start time for the error
//! messages. The kernel releases a `flock` when its holder exits however it exits (a kill or an
//! abort included), so a lock file left behind by a dead holder is simply taken again: there
//! is no stale-lock guess by pid, which a reused pid would fool, and no take-over race, since
//! exactly one process gets the `flock`. The holder removes the file when the [`JobLock`]
//! drops; a process that opened the file just before that removal would lock an orphaned
//! inode, so a new holder checks that the path still names the file it locked and retries if
//! not.
//!
//! Lock files written by builds before the `flock` (their record has no `flock` field) may
//! still be held the old way, by existence: such a record naming a live pid on this host is
//! treated as held, one naming a gone pid is taken over with a log line, and one from another
//! host is treated as held (it can't be checked from here). A `flock` record from another host
//! is treated as held too, since a `flock` on a shared network folder need not reach across
//! hosts.

use anyhow::Context;
use serde::{Deserialize, Serialize};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// Who holds a lock: the content of the `lock` file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LockHolder {
    /// Process id of the holder.
    pub pid: u32,
    /// `/etc/hostname` of the holder's machine (`"unknown"` when unreadable).
    pub hostname: String,
    /// When the holder took the lock, seconds since the Unix epoch.
    pub started_unix_s: u64,
    /// Whether the holder holds it by `flock` (every build since session 12); `false` in the
    /// records of older builds, which held it by the file's existence.
    #[serde(default)]
    pub flock: bool,
}

/// This machine's name: `/etc/hostname`, trimmed, or `"unknown"`.
pub fn hostname() -> String {
    std::fs::read_to_string("/etc/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

fn now_unix_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// Whether the holder of a pre-`flock` record still runs: `Ok(false)` only when that can be
/// checked and it does not; `Err(why)` when it can't be checked.
fn running(holder: &LockHolder, this_host: &str) -> Result<bool, String> {
    if holder.hostname == "unknown" || this_host == "unknown" {
        return Err(
            "a hostname is unknown, so whether its holder still runs can't be checked".into(),
        );
    }
    if holder.hostname != this_host {
        return Err(format!(
            "it was taken on host {:?}, not this one ({this_host:?}), so whether its holder still \
             runs can't be checked from here",
            holder.hostname
        ));
    }
    if !Path::new("/proc/self").exists() {
        return Err("this system has no /proc to check its holder with".into());
    }
    Ok(Path::new(&format!("/proc/{}", holder.pid)).exists())
}

/// The holder recorded in `path` while another process holds its `flock`: that process may not
/// have written its record yet, so an empty or unreadable file is read again a few times;
/// `None` if it stays so (or the file is gone).
fn read_live_holder(path: &Path) -> Option<LockHolder> {
    for _ in 0..5 {
        match std::fs::read_to_string(path) {
            Ok(text) => {
                if let Ok(h) = serde_json::from_str(&text) {
                    return Some(h);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
            Err(_) => {}
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    None
}

/// Whether `path` still names the file `file` was opened from (same device and inode).
#[cfg(unix)]
fn names(path: &Path, file: &std::fs::File) -> std::io::Result<bool> {
    use std::os::unix::fs::MetadataExt;
    let (ours, now) = match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => (a, b),
        (_, Err(e)) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        (Err(e), _) | (_, Err(e)) => return Err(e),
    };
    Ok(ours.dev() == now.dev() && ours.ino() == now.ino())
}

#[cfg(not(unix))]
fn names(path: &Path, _file: &std::fs::File) -> std::io::Result<bool> {
    Ok(path.exists())
}

/// The lock on a job folder, held for the life of the value (see the module docs).
#[derive(Debug)]
pub struct JobLock {
    path: PathBuf,
    me: LockHolder,
    /// The open lock file; its `flock` is released when it closes.
    _file: std::fs::File,
}

impl JobLock {
    /// Takes `<dir>/lock` (the folder must exist). Errors: a live holder (naming the lock file,
    /// its pid and host, and the fix), a pre-`flock` or other-host holder that can't be
    /// checked (likewise, with the hint to delete the file if it is gone), and I/O errors. A
    /// lock file whose holder is gone is taken over with a line on stderr.
    pub fn acquire(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join("lock");
        let me = LockHolder {
            pid: std::process::id(),
            hostname: hostname(),
            started_unix_s: now_unix_s(),
            flock: true,
        };
        let text = serde_json::to_string(&me)?;
        // A few rounds, in case the file we locked was removed by its previous holder's
        // release between our open and our lock (see the module docs).
        for _ in 0..4 {
            let mut file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .with_context(|| format!("opening {}", path.display()))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    return Err(match read_live_holder(&path) {
                        Some(h) => held_error(&path, &h, None),
                        None => anyhow::anyhow!(
                            "{} is locked by another process (which has not written its record \
                            yet): another process is running this experiment's runs in this \
                            --out. Wait for it, or use another --out",
                            path.display()
                        ),
                    });
                }
                Err(std::fs::TryLockError::Error(e)) => {
                    return Err(e).with_context(|| format!("locking {}", path.display()))
                }
            }
            if !names(&path, &file).with_context(|| format!("checking {}", path.display()))? {
                continue;
            }
            let mut previous = String::new();
            file.read_to_string(&mut previous)
                .with_context(|| format!("reading {}", path.display()))?;
            if let Ok(holder) = serde_json::from_str::<LockHolder>(&previous) {
                let age = now_unix_s().saturating_sub(holder.started_unix_s);
                if holder.flock && holder.hostname != me.hostname {
                    return Err(held_error(
                        &path,
                        &holder,
                        Some(format!(
                            "it was taken on host {:?}, not this one ({:?}), whose lock may not \
                            reach here",
                            holder.hostname, me.hostname
                        )),
                    ));
                }
                if !holder.flock {
                    match running(&holder, &me.hostname) {
                        Ok(true) => return Err(held_error(&path, &holder, None)),
                        Err(why) => return Err(held_error(&path, &holder, Some(why))),
                        Ok(false) => {}
                    }
                }
                eprintln!(
                    "taking over the lock {} left by pid {} on {} (taken {age} s ago), which is \
                    not running",
                    path.display(),
                    holder.pid,
                    holder.hostname
                );
            }
            file.set_len(0)
                .and_then(|()| file.seek(std::io::SeekFrom::Start(0)).map(|_| ()))
                .and_then(|()| file.write_all(text.as_bytes()))
                .and_then(|()| file.flush())
                .with_context(|| format!("writing {}", path.display()))?;
            return Ok(Self {
                path,
                me,
                _file: file,
            });
        }
        anyhow::bail!(
            "could not take {}: other processes kept taking and releasing it",
            path.display()
        )
    }
}

/// The error for a lock held by `holder`; `unchecked` says why its liveness can't be checked
/// when it can't.
fn held_error(path: &Path, holder: &LockHolder, unchecked: Option<String>) -> anyhow::Error {
    let age = now_unix_s().saturating_sub(holder.started_unix_s);
    match unchecked {
        None => anyhow::anyhow!(
            "{} is held by pid {} on {} (taken {age} s ago): another process is running this \
            experiment's runs in this --out, and two would overwrite each other's job files. \
            Wait for it, or use another --out; if that process is not running, delete {}",
            path.display(),
            holder.pid,
            holder.hostname,
            path.display()
        ),
        Some(why) => anyhow::anyhow!(
            "{} is held by pid {} on {} (taken {age} s ago); {why}, so it is treated as live. If \
            that process is not running, delete {} (or use another --out)",
            path.display(),
            holder.pid,
            holder.hostname,
            path.display()
        ),
    }
}

impl Drop for JobLock {
    /// Removes the lock file if it is still ours, before the `flock` is released with the file
    /// (a file rewritten by someone else is left alone).
    fn drop(&mut self) {
        let ours = std::fs::read_to_string(&self.path)
            .ok()
            .and_then(|t| serde_json::from_str::<LockHolder>(&t).ok())
            .is_some_and(|h| h == self.me);
        if ours {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// For tests: the record a pre-`flock` build left behind when its holder (a finished child
/// process of this one, so a pid that is gone) died on this host.
#[cfg(test)]
pub(crate) fn legacy_dead_holder_record() -> String {
    let mut child = std::process::Command::new("true").spawn().expect("true");
    let dead = child.id();
    child.wait().expect("child exits");
    format!(
        r#"{{"pid":{dead},"hostname":{:?},"started_unix_s":0}}"#,
        hostname()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("sp-ch6lock-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    /// A lock file naming a holder on another host is not taken over, whether that holder used
    /// the `flock` (which may not reach across hosts) or a pre-`flock` build (whose pid can't be
    /// checked here): the error says so, names the file and the pid, tells to delete it, and
    /// the file is left as it was.
    #[test]
    fn a_lock_from_another_host_is_treated_as_live() {
        for flock in [false, true] {
            let dir = tmp(&format!("host-{flock}"));
            let other = LockHolder {
                pid: 1,
                hostname: format!("{}-not-this-one", hostname()),
                started_unix_s: now_unix_s(),
                flock,
            };
            let path = dir.join("lock");
            std::fs::write(&path, serde_json::to_string(&other).unwrap()).unwrap();
            let e = JobLock::acquire(&dir).unwrap_err().to_string();
            assert!(
                e.contains(&path.display().to_string()) && e.contains("pid 1 "),
                "{e}"
            );
            assert!(e.contains("not this one") && e.contains("delete"), "{e}");
            assert_eq!(
                std::fs::read_to_string(&path).unwrap(),
                serde_json::to_string(&other).unwrap()
            );
            std::fs::remove_dir_all(&dir).ok();
        }
    }

    /// While held, a second acquire (another open file, as another process would have) is
    /// refused with the holder's pid; the refusal leaves the holder's record intact.
    #[test]
    fn a_held_lock_refuses_a_second_acquire() {
        let dir = tmp("held");
        let lock = JobLock::acquire(&dir).expect("free");
        let record = std::fs::read_to_string(dir.join("lock")).unwrap();
        let e = JobLock::acquire(&dir).unwrap_err().to_string();
        assert!(
            e.contains(&format!("pid {} ", std::process::id())) && e.contains("is held by"),
            "{e}"
        );
        assert!(!e.contains("  "), "a message line broke badly: {e}");
        assert_eq!(std::fs::read_to_string(dir.join("lock")).unwrap(), record);
        drop(lock);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A `flock` record left behind with nobody holding the `flock` (its holder was killed) is
    /// taken over even when the pid it names is alive (here: this process's own pid, as a
    /// reused pid would be): liveness is the kernel's lock, not the pid. A pre-`flock` record
    /// naming a live pid on this host is still refused, and one naming a gone pid is taken
    /// over.
    #[test]
    fn a_dead_flock_holder_is_taken_over_even_when_its_pid_is_reused() {
        let dir = tmp("reuse");
        let path = dir.join("lock");
        let left = LockHolder {
            pid: std::process::id(),
            hostname: hostname(),
            started_unix_s: 0,
            flock: true,
        };
        std::fs::write(&path, serde_json::to_string(&left).unwrap()).unwrap();
        let lock = JobLock::acquire(&dir).expect("nobody holds the flock");
        let now: LockHolder =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert!(now.flock && now.started_unix_s > 0, "{now:?}");
        drop(lock);
        assert!(!path.exists());

        let legacy_live = LockHolder {
            flock: false,
            ..left.clone()
        };
        std::fs::write(&path, serde_json::to_string(&legacy_live).unwrap()).unwrap();
        let e = JobLock::acquire(&dir).unwrap_err().to_string();
        assert!(e.contains(&format!("pid {} ", std::process::id())), "{e}");

        std::fs::write(&path, legacy_dead_holder_record()).unwrap();
        drop(JobLock::acquire(&dir).expect("a gone pre-flock holder is taken over"));
        assert!(!path.exists());
        std::fs::remove_dir_all(&dir).ok();
    }

    /// `names` tells a file that is still at its path from one that was removed (or removed
    /// and created anew) since it was opened: the check that keeps a new holder off an
    /// orphaned inode.
    #[test]
    fn names_detects_a_removed_or_replaced_file() {
        let dir = tmp("names");
        let path = dir.join("lock");
        std::fs::write(&path, "").unwrap();
        let file = std::fs::File::open(&path).unwrap();
        assert!(names(&path, &file).unwrap());
        std::fs::remove_file(&path).unwrap();
        assert!(!names(&path, &file).unwrap());
        std::fs::write(&path, "").unwrap();
        assert!(!names(&path, &file).unwrap());
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The lock file holds this process's pid and hostname while held, and is gone after the
    /// drop; a lock file replaced by another holder is left alone by the drop.
    #[test]
    fn the_lock_records_its_holder_and_is_released_on_drop() {
        let dir = tmp("drop");
        let lock = JobLock::acquire(&dir).expect("free");
        let h: LockHolder =
            serde_json::from_str(&std::fs::read_to_string(dir.join("lock")).unwrap()).unwrap();
        assert_eq!((h.pid, h.hostname), (std::process::id(), hostname()));
        drop(lock);
        assert!(!dir.join("lock").exists());
        let lock = JobLock::acquire(&dir).expect("free again");
        let other = r#"{"pid":1,"hostname":"elsewhere","started_unix_s":0,"flock":true}"#;
        std::fs::write(dir.join("lock"), other).unwrap();
        drop(lock);
        assert_eq!(std::fs::read_to_string(dir.join("lock")).unwrap(), other);
        std::fs::remove_dir_all(&dir).ok();
    }
}

//! The lock of a folder of checkpointed runs: one process at a time may run the jobs of a ch. 6
//! job folder `<out>/ch6/<exp>/jobs/<profile>-seed<seed>/` or the runs of a ch. 8 suite's
//! `<out>/ch8/<exp>/checkpoints/`, since two would rewrite each other's checkpoints, logs and
//! reports (and do each other's work twice).
//!
//! The lock is a file `lock` in the folder, created with `create_new` (so exactly one of
//! two racing processes gets it) and holding the holder's pid, hostname and start time. It is
//! removed when the [`JobLock`] drops, on success and on error paths alike; a panic that
//! aborts or a kill leaves it behind, hence the stale check: a lock whose holder ran on this
//! host and whose `/proc/<pid>` is gone is taken over with a log line. A lock taken on another
//! host (or where the hostname is unknown, or without `/proc`) can't be checked and is treated
//! as live; the error says to delete the file if its holder is gone.

use anyhow::Context;
use serde::{Deserialize, Serialize};
use std::io::Write;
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

/// Whether `holder` still runs: `Ok(false)` only when that can be checked and it does not;
/// `Err(why)` when it can't be checked.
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

/// The holder recorded in `path`. A lock just created by another process may still be empty,
/// so an unreadable file is read again a few times before it is an error.
fn read_holder(path: &Path) -> anyhow::Result<Option<LockHolder>> {
    let mut last = String::new();
    for _ in 0..5 {
        match std::fs::read_to_string(path) {
            Ok(text) => match serde_json::from_str(&text) {
                Ok(h) => return Ok(Some(h)),
                Err(e) => last = e.to_string(),
            },
            // Released between our create and our read: try to create it again.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => last = e.to_string(),
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    anyhow::bail!(
        "{} exists but is not a readable lock ({last}); if no other process runs on this job \
         folder, delete it",
        path.display()
    )
}

/// The lock on a job folder, held for the life of the value (see the module docs).
#[derive(Debug)]
pub struct JobLock {
    path: PathBuf,
    me: LockHolder,
}

impl JobLock {
    /// Takes `<dir>/lock` (the folder must exist). Errors: a live holder (naming the lock file,
    /// its pid and host, and the fix), a holder that can't be checked (likewise, with the hint
    /// to delete the file if it is gone), and I/O errors. A stale lock (its holder ran on this
    /// host and has no `/proc/<pid>`) is taken over with a line on stderr.
    pub fn acquire(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join("lock");
        let me = LockHolder {
            pid: std::process::id(),
            hostname: hostname(),
            started_unix_s: now_unix_s(),
        };
        let text = serde_json::to_string(&me)?;
        // At most: find a stale lock, remove it, create ours (a few rounds in case another
        // process races us for the same stale lock; `create_new` decides who wins).
        for _ in 0..4 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    if let Err(e) = f.write_all(text.as_bytes()) {
                        // Ours but unreadable: remove it rather than leave a lock nobody holds.
                        let _ = std::fs::remove_file(&path);
                        return Err(e).with_context(|| format!("writing {}", path.display()));
                    }
                    return Ok(Self { path, me });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(e).with_context(|| format!("creating {}", path.display())),
            }
            let Some(holder) = read_holder(&path)? else {
                continue;
            };
            let age = now_unix_s().saturating_sub(holder.started_unix_s);
            match running(&holder, &me.hostname) {
                Ok(true) => anyhow::bail!(
                    "{} is held by pid {} on {} (taken {age} s ago): another process is running \
                     this experiment's runs in this --out, and two would overwrite each other's \
                     job files. Wait for it, or use another --out; if that process is not running, \
                     delete {}",
                    path.display(),
                    holder.pid,
                    holder.hostname,
                    path.display()
                ),
                Err(why) => anyhow::bail!(
                    "{} is held by pid {} on {} (taken {age} s ago); {why}, so it is treated as \
                     live. If that process is not running, delete {} (or use another --out)",
                    path.display(),
                    holder.pid,
                    holder.hostname,
                    path.display()
                ),
                Ok(false) => {
                    eprintln!(
                        "taking over the stale lock {}: its holder, pid {} on {} (taken {age} s \
                         ago), is not running",
                        path.display(),
                        holder.pid,
                        holder.hostname
                    );
                    match std::fs::remove_file(&path) {
                        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                            return Err(e).with_context(|| format!("removing {}", path.display()))
                        }
                        _ => {}
                    }
                }
            }
        }
        anyhow::bail!(
            "could not take {}: other processes kept taking it",
            path.display()
        )
    }
}

impl Drop for JobLock {
    /// Removes the lock file if it is still ours (a process that wrongly took it over as stale
    /// keeps its own).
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

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("sp-ch6lock-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    /// A lock file naming a holder on another host is not taken over (its pid can't be
    /// checked here): the error says so, names the file and the pid, and tells to delete it.
    #[test]
    fn a_lock_from_another_host_is_treated_as_live() {
        let dir = tmp("host");
        let other = LockHolder {
            pid: 1,
            hostname: format!("{}-not-this-one", hostname()),
            started_unix_s: now_unix_s(),
        };
        let path = dir.join("lock");
        std::fs::write(&path, serde_json::to_string(&other).unwrap()).unwrap();
        let e = JobLock::acquire(&dir).unwrap_err().to_string();
        assert!(
            e.contains(&path.display().to_string()) && e.contains("pid 1 "),
            "{e}"
        );
        assert!(
            e.contains("can't be checked") && e.contains("delete"),
            "{e}"
        );
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            serde_json::to_string(&other).unwrap()
        );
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
        let other = r#"{"pid":1,"hostname":"elsewhere","started_unix_s":0}"#;
        std::fs::write(dir.join("lock"), other).unwrap();
        drop(lock);
        assert_eq!(std::fs::read_to_string(dir.join("lock")).unwrap(), other);
        std::fs::remove_dir_all(&dir).ok();
    }
}

//! One training process per run directory. A run that starts or resumes takes `run.lock` in its
//! directory (created exclusively, holding the process id and host) and removes it when it
//! ends, so a second `peerrl train`, `online`, `finetune` or sweep worker pointed at the same
//! directory — two sweeps of one plan, a resume while the run still goes — stops with a clear
//! error instead of interleaving its checkpoints and logs with the first one's. A lock left by
//! a process that no longer runs on this host (killed, machine rebooted) is taken over.

use std::fs::{self, OpenOptions};
use std::io::{ErrorKind, Write};
use std::path::{Path, PathBuf};

use super::RunError;

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = "run.lock";

/// A held run-directory lock; dropping it releases the directory.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
}

impl RunLock {
    /// Takes the lock of the existing directory `dir`.
    ///
    /// # Errors
    /// [`RunError::Config`] when a live process holds it (or one on another host, which cannot
    /// be checked from here), [`RunError::Io`] when the file cannot be written.
    pub fn acquire(dir: &Path) -> Result<RunLock, RunError> {
        let path = dir.join(LOCK_FILE);
        let host = host_name();
        for _ in 0..2 {
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut file) => {
                    writeln!(file, "{} {host}", std::process::id())
                        .map_err(|e| RunError::io(&path, e))?;
                    return Ok(RunLock { path });
                }
                Err(e) if e.kind() == ErrorKind::AlreadyExists => {
                    let (pid, holder_host) = read_holder(&path);
                    match pid {
                        Some(pid) if holder_host == host && !process_runs(pid) => {
                            fs::remove_file(&path).map_err(|e| RunError::io(&path, e))?;
                        }
                        _ => {
                            return Err(RunError::Config(format!(
                                "{} is in use by peerrl process {} on {}; if no such process \
                                 runs, remove {}",
                                dir.display(),
                                pid.map_or_else(|| "?".to_string(), |p| p.to_string()),
                                if holder_host.is_empty() {
                                    "?"
                                } else {
                                    &holder_host
                                },
                                path.display()
                            )));
                        }
                    }
                }
                Err(e) => return Err(RunError::io(&path, e)),
            }
        }
        Err(RunError::Config(format!(
            "{} could not be locked: another process keeps taking {}",
            dir.display(),
            path.display()
        )))
    }
}

/// Whether a running process holds the lock of `dir` (or one on another host, which cannot be
/// checked from here and so counts as running).
pub fn is_held(dir: &Path) -> bool {
    let path = dir.join(LOCK_FILE);
    if !path.exists() {
        return false;
    }
    match read_holder(&path) {
        (Some(pid), host) if host == host_name() => process_runs(pid),
        _ => true,
    }
}

/// The process id and host a lock file names (`None` and empty where it names none).
fn read_holder(path: &Path) -> (Option<u32>, String) {
    let text = fs::read_to_string(path).unwrap_or_default();
    let mut fields = text.split_whitespace();
    let pid = fields.next().and_then(|p| p.parse().ok());
    (pid, fields.next().unwrap_or_default().to_string())
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Nothing to do about a lock that cannot be removed: the next run takes it over once
        // this process has ended.
        let _ = fs::remove_file(&self.path);
    }
}

/// This machine's name, as the kernel reports it (empty where it does not).
fn host_name() -> String {
    fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| fs::read_to_string("/etc/hostname"))
        .map(|name| name.trim().to_string())
        .unwrap_or_default()
}

/// Whether process `pid` runs on this host. Where the process table cannot be read, every
/// process is taken to run, so a lock is never taken from a live run.
fn process_runs(pid: u32) -> bool {
    let proc = Path::new("/proc");
    !proc.join("self").exists() || proc.join(pid.to_string()).exists()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_refuses_a_second_holder_until_released() {
        let dir = tempfile::tempdir().unwrap();
        let lock = RunLock::acquire(dir.path()).unwrap();
        let text = fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        assert!(
            text.starts_with(&format!("{} ", std::process::id())),
            "{text}"
        );
        let refused = RunLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(
            refused.contains(&format!("in use by peerrl process {}", std::process::id())),
            "{refused}"
        );
        assert!(is_held(dir.path()));
        drop(lock);
        assert!(!dir.path().join(LOCK_FILE).exists());
        assert!(!is_held(dir.path()));
        RunLock::acquire(dir.path()).unwrap();
    }

    #[test]
    fn a_lock_of_an_ended_process_is_taken_over_and_one_from_another_host_is_not() {
        let dir = tempfile::tempdir().unwrap();
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let ended = child.id();
        child.wait().unwrap();
        let path = dir.path().join(LOCK_FILE);
        fs::write(&path, format!("{ended} {}\n", host_name())).unwrap();
        assert!(!is_held(dir.path()), "its process has ended");
        let lock = RunLock::acquire(dir.path()).unwrap();
        assert!(
            fs::read_to_string(&path)
                .unwrap()
                .starts_with(&std::process::id().to_string())
        );
        drop(lock);

        fs::write(&path, format!("{ended} another-host\n")).unwrap();
        assert!(is_held(dir.path()), "cannot be checked, so counts as held");
        let refused = RunLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(refused.contains("on another-host"), "{refused}");
        fs::write(&path, "not a lock").unwrap();
        let refused = RunLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(refused.contains("remove"), "{refused}");
    }
}

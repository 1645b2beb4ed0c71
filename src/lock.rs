//! The exclusive lock of an output directory: `DIR/.lock`, held with an advisory `flock` by
//! every command that writes runs there (`train`, `sweep`, `reproduce`, `merge --out`), so
//! that two processes never append to or replace the same `runs.jsonl`. The file holds the
//! holder's pid and host, for the message a second process gets. The kernel drops an
//! `flock` when its holder exits, however it exits, so a lock left by a dead process is
//! simply taken over.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};

/// File name of the lock inside an output directory.
pub(crate) const LOCK_FILE: &str = ".lock";

/// A held lock of an output directory; released when dropped (or when the process ends).
#[derive(Debug)]
pub struct DirLock {
    _file: File,
    path: PathBuf,
}

/// This machine's host name (`unknown` when it cannot be read).
pub fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname writes at most that many bytes.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return "unknown".into();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

impl DirLock {
    /// Take the lock of `dir` (which must exist), or fail with a bad-input error naming the
    /// process that holds it.
    pub fn acquire(dir: &Path) -> crate::Result<DirLock> {
        let path = dir.join(LOCK_FILE);
        let not_plain = || {
            crate::Error::bad(format!(
                "{}: not a plain file (a symbolic link, a directory or a device); the lock of \
                 {} must be one, so that taking it writes nothing elsewhere: remove it",
                path.display(),
                dir.display()
            ))
        };
        use std::os::unix::fs::OpenOptionsExt;
        // Never through a symbolic link: the lock is written to, and a link would aim that
        // write at a file that is not ours (nor waiting on a FIFO put in its place).
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
            .open(&path)
            .map_err(|e| match e.raw_os_error() {
                Some(libc::ELOOP) | Some(libc::EISDIR) => not_plain(),
                _ => crate::Error::io(&path, e),
            })?;
        if !file.metadata().is_ok_and(|m| m.is_file()) {
            return Err(not_plain());
        }
        // SAFETY: flock on a file descriptor this function owns.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc != 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.split_whitespace().collect::<Vec<_>>();
                let who = match holder.as_slice() {
                    [pid, host, ..] => format!("process {pid} on {host}"),
                    [pid] => format!("process {pid}"),
                    [] => "another process".to_string(),
                };
                return Err(crate::Error::bad(format!(
                    "{} is in use by {who} (lock {}); wait for it to finish, or choose \
                     another output directory",
                    dir.display(),
                    path.display()
                )));
            }
            if matches!(
                err.raw_os_error(),
                Some(libc::ENOLCK) | Some(libc::EOPNOTSUPP) | Some(libc::ENOSYS)
            ) {
                // A file system without locks (some network mounts): better to run unguarded
                // than not at all.
                eprintln!(
                    "standup: {}: cannot lock ({err}); going on without the lock",
                    path.display()
                );
            } else {
                return Err(crate::Error::io(&path, err));
            }
        }
        let stamp = format!("{} {}\n", std::process::id(), host_name());
        file.set_len(0)
            .and_then(|_| file.rewind())
            .and_then(|_| file.write_all(stamp.as_bytes()))
            .and_then(|_| file.flush())
            .map_err(|e| crate::Error::io(&path, e))?;
        // Temporaries of writers killed mid-write in this directory (a merge, a policy).
        crate::atomic_write::remove_stale_temporaries(dir);
        crate::atomic_write::remove_stale_temporaries(&dir.join("policies"));
        Ok(DirLock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

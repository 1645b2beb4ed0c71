//! Whole-file writes: the one way every output file (records, tables, policies, pictures,
//! reports) is written.
//!
//! A regular file (or a missing one) is replaced through a temporary file beside it and a
//! rename, so that a reader never sees half a file. What is not a regular file is never
//! replaced: a symbolic link is followed (its target is written, the link stays), and a
//! FIFO, a terminal or another device is written through, as a shell's `>` would (`--csv
//! /dev/stdout`). The temporaries carry their writer's process id,
//! `.NAME.PID.XXXXXX.tmp`; those of processes that are gone (killed mid-write) are removed
//! by the next write into the same directory ([`remove_stale_temporaries`]).

use std::collections::HashSet;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

/// Suffix of every temporary file.
const TMP_SUFFIX: &str = ".tmp";

/// A temporary file younger than this is never removed as stale, whoever wrote it: a writer
/// on another machine sharing the directory has a process id this machine cannot check.
const STALE_AFTER: Duration = Duration::from_secs(60);

/// Write `path` whole. A regular or missing file is replaced through a temporary file of a
/// unique name beside it and a rename (two writers of the same file never share a temporary;
/// the last rename wins whole); a symbolic link's target is written in its place; a FIFO or
/// device is written through. Errors name the path.
pub fn write_atomic(path: &Path, bytes: impl AsRef<[u8]>) -> crate::Result<()> {
    let err = |e: std::io::Error| crate::Error::io(path, e);
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => match std::fs::metadata(path) {
            Ok(t) if t.is_file() => {
                let target = std::fs::canonicalize(path).map_err(err)?;
                replace(&target, bytes.as_ref()).map_err(|e| match e {
                    crate::Error::BadInput(m) => crate::Error::bad(format!(
                        "{} (the target of the link {})",
                        m,
                        path.display()
                    )),
                    other => other,
                })
            }
            Ok(t) if t.is_dir() => Err(crate::Error::bad(format!(
                "{}: a link to a directory, not a file",
                path.display()
            ))),
            Ok(_) => write_through(path, bytes.as_ref()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(crate::Error::bad(format!(
                "{}: a symbolic link to {}, which does not exist",
                path.display(),
                std::fs::read_link(path)
                    .map(|t| t.display().to_string())
                    .unwrap_or_else(|_| "?".into())
            ))),
            Err(e) => Err(err(e)),
        },
        Ok(m) if !m.is_file() && !m.is_dir() => write_through(path, bytes.as_ref()),
        _ => replace(path, bytes.as_ref()),
    }
}

/// Write into an existing file that is not a regular one (a FIFO, a device), as it is. A
/// reader that closed its end (`--csv /dev/stdout | head`) ends the command quietly, as a
/// closed standard output does ([`crate::Error::is_broken_pipe`]).
fn write_through(path: &Path, bytes: &[u8]) -> crate::Result<()> {
    let err = |e: std::io::Error| {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            crate::Error::Other(anyhow::Error::from(e).context(path.display().to_string()))
        } else {
            crate::Error::io(path, e)
        }
    };
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(err)?;
    f.write_all(bytes).and_then(|_| f.flush()).map_err(err)
}

/// Replace the regular (or missing) file `path` through a temporary file and a rename.
fn replace(path: &Path, bytes: &[u8]) -> crate::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let err = |e: std::io::Error| crate::Error::io(path, e);
    clean_once(dir);
    let mut tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}.{}.", std::process::id()))
        .suffix(TMP_SUFFIX)
        .tempfile_in(dir)
        .map_err(err)?;
    tmp.write_all(bytes).map_err(err)?;
    #[cfg(unix)]
    {
        // A temporary file is private (0600); the file it becomes is as readable as any
        // other the process writes.
        use std::os::unix::fs::PermissionsExt;
        let _ = tmp
            .as_file()
            .set_permissions(std::fs::Permissions::from_mode(0o644));
    }
    tmp.persist(path).map_err(|e| err(e.error))?;
    Ok(())
}

/// [`remove_stale_temporaries`] of `dir`, once per directory in this process (a directory of
/// many policies is listed once, not once per file).
fn clean_once(dir: &Path) {
    static CLEANED: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);
    let key = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    let first = CLEANED
        .lock()
        .map(|mut g| g.get_or_insert_with(HashSet::new).insert(key))
        .unwrap_or(false);
    if first {
        remove_stale_temporaries(dir);
    }
}

/// The process id in the name of a temporary file of [`write_atomic`]
/// (`.NAME.PID.XXXXXX.tmp`), if it is one.
fn temporary_pid(name: &str) -> Option<u32> {
    let rest = name.strip_prefix('.')?.strip_suffix(TMP_SUFFIX)?;
    let (rest, random) = rest.rsplit_once('.')?;
    if random.is_empty() || !random.chars().all(|c| c.is_ascii_alphanumeric()) {
        return None;
    }
    let (target, pid) = rest.rsplit_once('.')?;
    if target.is_empty() || pid.is_empty() || !pid.chars().all(|c| c.is_ascii_digit()) {
        return None;
    }
    pid.parse().ok()
}

/// Remove the temporary files that writers killed mid-write left in `dir`: regular files
/// named as [`write_atomic`] names them, whose process is gone (Linux: no `/proc/PID`) and
/// which nothing has written to for [`STALE_AFTER`]. Nothing else is touched; errors are
/// ignored (a file another cleaner removed first, a directory that cannot be read).
pub fn remove_stale_temporaries(dir: &Path) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let me = std::process::id();
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = name.to_str().and_then(temporary_pid) else {
            continue;
        };
        if pid == me || Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        let path = e.path();
        let Ok(m) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        let old = m
            .modified()
            .ok()
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age >= STALE_AFTER);
        if m.is_file() && old {
            let _ = std::fs::remove_file(&path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporary_names_are_recognised() {
        assert_eq!(temporary_pid(".runs.jsonl.4242.AbC123.tmp"), Some(4242));
        assert_eq!(temporary_pid(".x.policy.7.q1w2e3.tmp"), Some(7));
        assert_eq!(temporary_pid(".runs.jsonl.AbC123.tmp"), None);
        assert_eq!(temporary_pid("runs.jsonl.12.AbC123.tmp"), None);
        assert_eq!(temporary_pid(".runs.jsonl.12.AbC123.txt"), None);
        assert_eq!(temporary_pid("..12.ab.tmp"), None);
    }
}

//! Whole-file writes: the one way every output file (records, tables, policies, pictures,
//! reports) is replaced.

use std::path::Path;

/// Write `path` through a temporary file of a unique name beside it and a rename, so that a
/// reader never sees half a file and two writers of the same file never share a temporary
/// (the last rename wins whole). Errors name the path.
pub fn write_atomic(path: &Path, bytes: impl AsRef<[u8]>) -> crate::Result<()> {
    use std::io::Write;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let err = |e: std::io::Error| crate::Error::io(path, e);
    let mut tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(err)?;
    tmp.write_all(bytes.as_ref()).map_err(err)?;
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

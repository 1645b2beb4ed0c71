use clap::Parser;
use std::path::{Path, PathBuf};

/// Name prefix of the private runtime directories below.
const RUNTIME_PREFIX: &str = "standup-runtime-";

/// A runtime directory this process made for Mesa; removed when dropped (at the end of
/// `main`, or while a panic unwinds).
struct RuntimeDir(PathBuf);

impl Drop for RuntimeDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Remove the runtime directories of processes that are gone (killed before they could
/// remove their own): `standup-runtime-PID` in the temporary directory, a real directory of
/// this user, with no process PID. Linux only (/proc says which processes exist).
fn remove_stale_runtime_dirs(tmp: &Path) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(tmp) else {
        return;
    };
    // SAFETY: getuid has no preconditions.
    let uid = unsafe { libc::getuid() };
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = name
            .to_str()
            .and_then(|n| n.strip_prefix(RUNTIME_PREFIX))
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        if pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        use std::os::unix::fs::MetadataExt;
        match std::fs::symlink_metadata(e.path()) {
            Ok(m) if m.is_dir() && m.uid() == uid => {
                let _ = std::fs::remove_dir_all(e.path());
            }
            _ => {}
        }
    }
}

/// Mesa's Vulkan and GL drivers print "XDG_RUNTIME_DIR is invalid or not set" when probed
/// without one (every `--backend auto` run on a machine without a desktop session). Give
/// them a private directory, as a desktop session would, removed again when the process
/// ends (and, when it was killed first, by the next run). Done first, while the process has
/// one thread.
fn ensure_runtime_dir() -> Option<RuntimeDir> {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return None;
    }
    let tmp = std::env::temp_dir();
    remove_stale_runtime_dirs(&tmp);
    let dir = tmp.join(format!("{RUNTIME_PREFIX}{}", std::process::id()));
    // One level, private from the start: a temporary directory that does not exist is not
    // made (nor its parents), and then Mesa goes without.
    use std::os::unix::fs::DirBuilderExt;
    if std::fs::DirBuilder::new().mode(0o700).create(&dir).is_err() {
        return None;
    }
    std::env::set_var("XDG_RUNTIME_DIR", &dir);
    Some(RuntimeDir(dir))
}

fn main() {
    let runtime = ensure_runtime_dir();
    // clap exits by itself on --help and on bad flags: clean up first.
    let cli = match standup::cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            drop(runtime);
            e.exit()
        }
    };
    let code = match standup::cli::run(cli) {
        Ok(()) => 0,
        // The reader closed the pipe: what it wanted it has; nothing to report.
        Err(e) if e.is_broken_pipe() => 0,
        Err(e) => {
            // A closed or full stderr loses the message, not the exit code.
            use std::io::Write as _;
            let _ = writeln!(std::io::stderr(), "standup: {e}");
            e.exit_code()
        }
    };
    // `exit` runs no destructors.
    drop(runtime);
    std::process::exit(code);
}

use clap::Parser;

/// Mesa's Vulkan and GL drivers print "XDG_RUNTIME_DIR is invalid or not set" when probed
/// without one (every `--backend auto` run on a machine without a desktop session). Give
/// them a private directory, as a desktop session would. Done first, while the process has
/// one thread.
fn ensure_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("standup-runtime-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_err() {
        return;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
    }
    std::env::set_var("XDG_RUNTIME_DIR", &dir);
}

fn main() {
    ensure_runtime_dir();
    let cli = standup::cli::Cli::parse();
    let code = match standup::cli::run(cli) {
        Ok(()) => 0,
        // The reader closed the pipe: what it wanted it has; nothing to report.
        Err(e) if e.is_broken_pipe() => 0,
        Err(e) => {
            eprintln!("standup: {e}");
            e.exit_code()
        }
    };
    if let Some(dir) = std::env::var_os("XDG_RUNTIME_DIR") {
        let dir = std::path::PathBuf::from(dir);
        if dir.starts_with(std::env::temp_dir())
            && dir
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("standup-runtime-"))
        {
            let _ = std::fs::remove_dir(&dir);
        }
    }
    std::process::exit(code);
}

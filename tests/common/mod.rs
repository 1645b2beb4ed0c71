//! What several integration tests share.

use std::process::{Command, Output};

/// Run the `standup` binary with `args` (Mesa gets a runtime directory); its output.
pub fn standup(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(args)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .expect("run standup")
}

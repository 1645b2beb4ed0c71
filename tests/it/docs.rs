//! The repository documents itself: nothing in it points outside it, and the CLI reference in
//! `docs/cli.md` is the program's own `--help` and `standup config` output.

use crate::common;

use std::path::{Component, Path, PathBuf};

/// The repository root (where Cargo.toml is).
fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every text file a user reads or builds from: README, docs, sources, shaders, tests,
/// examples, benches, CI scripts.
fn text_files() -> Vec<PathBuf> {
    let root = root();
    let mut out = vec![root.join("README.md"), root.join("Cargo.toml")];
    for dir in [
        "docs", "src", "shaders", "tests", "examples", "benches", ".ci",
    ] {
        walk(&root.join(dir), &mut out);
    }
    out
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            walk(&p, out);
        } else if std::fs::read_to_string(&p).is_ok() {
            out.push(p);
        }
    }
}

/// `path` with `.` and `..` folded away, lexically.
fn normalise(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            c => out.push(c),
        }
    }
    out
}

/// What is wrong with the references in `text` (a file at `file`): names of documents that
/// are not in the repository, and `../` paths that leave it or lead nowhere.
fn outside_references(file: &Path, text: &str) -> Vec<String> {
    let root = root();
    let mut bad = Vec::new();
    // Built from parts so that this file does not match itself.
    let spec_section = ["SPEC", " §"].concat();
    let names = [
        spec_section.as_str(),
        &["SPEC", ".md"].concat(),
        &["DESIGN", ".md"].concat(),
        &["CLI", ".md"].concat(),
        &["..", "/shared"].concat(),
    ];
    for (n, line) in text.lines().enumerate() {
        for name in names {
            if line.contains(name) {
                bad.push(format!("{}:{}: `{name}`: {line}", file.display(), n + 1));
            }
        }
        let mut rest = line;
        while let Some(i) = rest.find("../") {
            // The path runs from the first `../` to the first character no path has.
            let start = rest[..i]
                .rfind(|c: char| !(c == '.' || c == '/'))
                .map_or(0, |j| j + 1);
            let tail = &rest[start..];
            let end = tail
                .find(|c: char| !(c.is_alphanumeric() || "._-/".contains(c)))
                .unwrap_or(tail.len());
            let target = &tail[..end];
            let base = file.parent().expect("a file has a directory");
            let resolved = normalise(&base.join(target));
            if !resolved.starts_with(&root) || !resolved.exists() {
                bad.push(format!(
                    "{}:{}: `{target}` leaves the repository or does not exist",
                    file.display(),
                    n + 1
                ));
            }
            rest = &tail[end.max(3)..];
        }
    }
    bad
}

#[test]
fn the_reference_check_catches_outside_paths() {
    let file = root().join("docs/model.md");
    let up = "..";
    assert!(outside_references(&file, &format!("see {up}/README.md")).is_empty());
    let shared = format!("see {up}/{up}/shared/notes.md");
    assert_eq!(outside_references(&file, &shared).len(), 2);
    let missing = format!("see {up}/nothing-here.md");
    assert_eq!(outside_references(&file, &missing).len(), 1);
    let s = ["(", "SPEC", " §3.6)"].concat();
    assert_eq!(outside_references(&file, &s).len(), 1);
}

#[test]
fn nothing_refers_outside_the_repository() {
    let mut bad = Vec::new();
    let files = text_files();
    assert!(files.len() > 50, "found only {} files", files.len());
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        bad.extend(outside_references(f, &text));
    }
    assert!(
        bad.is_empty(),
        "references outside the repository:\n{}",
        bad.join("\n")
    );
}

/// The subcommands of `standup`, in the order of `standup --help`.
const COMMANDS: &[&str] = &[
    "simulate",
    "bench",
    "train",
    "sweep",
    "merge",
    "table",
    "replay",
    "plot",
    "evaluate",
    "reproduce",
    "feasibility",
    "config",
];

/// The help texts and their generated reports say nothing of documents outside the repository.
#[test]
fn help_texts_refer_only_to_the_repository() {
    let cli = root().join("docs/cli.md");
    let mut bad = Vec::new();
    let top = common::standup(&["--help"]);
    bad.extend(outside_references(
        &cli,
        &String::from_utf8_lossy(&top.stdout),
    ));
    for c in COMMANDS {
        let o = common::standup(&[c, "--help"]);
        assert!(o.status.success(), "standup {c} --help failed");
        bad.extend(outside_references(
            &cli,
            &String::from_utf8_lossy(&o.stdout),
        ));
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// The generated blocks of `docs/cli.md`: (command line, text between the fences).
fn generated_blocks(doc: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut rest = doc;
    while let Some(i) = rest.find("<!-- generated: ") {
        let after = &rest[i + "<!-- generated: ".len()..];
        let line_end = after.find(" -->").expect("a closed marker");
        let command = after[..line_end].to_string();
        let body = &after[line_end..];
        let open = body.find("```").expect("a fence") + 3;
        let body = &body[open..];
        let text_start = body.find('\n').expect("fence line") + 1;
        let close = body[text_start..]
            .find("```\n<!-- end -->")
            .expect("a closing fence");
        out.push((command, body[text_start..text_start + close].to_string()));
        rest = &body[text_start + close..];
    }
    out
}

/// What a generated block should hold: the command's output.
fn output_of(command: &str) -> String {
    let args: Vec<&str> = command
        .strip_prefix("standup")
        .expect("a standup command")
        .split_whitespace()
        .collect();
    let o = common::standup(&args);
    assert!(o.status.success(), "{command} failed");
    String::from_utf8(o.stdout).unwrap()
}

/// `docs/cli.md` holds `--help` of every command and `standup config TASK` of every task, as
/// the program prints them now. `STANDUP_BLESS=1 cargo test --release --test it docs::`
/// rewrites the blocks.
#[test]
fn the_cli_reference_is_the_program_s_own_text() {
    let path = root().join("docs/cli.md");
    let doc = std::fs::read_to_string(&path).unwrap();
    let blocks = generated_blocks(&doc);
    let mut want: Vec<String> = vec!["standup --help".into()];
    want.extend(COMMANDS.iter().map(|c| format!("standup {c} --help")));
    want.extend(
        standup::config::TaskKind::ALL
            .iter()
            .map(|t| format!("standup config {t}")),
    );
    for w in &want {
        assert!(
            blocks.iter().any(|(c, _)| c == w),
            "docs/cli.md has no block for `{w}`"
        );
    }
    if std::env::var_os("STANDUP_BLESS").is_some() {
        let mut text = doc.clone();
        for (command, old) in &blocks {
            let marker = format!("<!-- generated: {command} -->");
            let at = text.find(&marker).unwrap();
            let fence = at + text[at..].find("```").unwrap();
            let start = fence + text[fence..].find('\n').unwrap() + 1;
            assert_eq!(&text[start..start + old.len()], old.as_str());
            text.replace_range(start..start + old.len(), &output_of(command));
        }
        std::fs::write(&path, text).unwrap();
        return;
    }
    for (command, text) in &blocks {
        assert_eq!(
            text,
            &output_of(command),
            "docs/cli.md: the block of `{command}` is stale; rerun with STANDUP_BLESS=1"
        );
    }
}

/// The README's shell commands (its ```sh blocks, but for the `cargo` and `.ci` set-up
/// lines), in their quick forms: `--seeds 2` and `--trials 3` wherever a command names seeds
/// or trials.
fn readme_script(readme: &str) -> String {
    let mut script = String::new();
    let mut in_sh = false;
    for line in readme.lines() {
        if line.trim_start().starts_with("```") {
            in_sh = !in_sh && line.trim() == "```sh";
            continue;
        }
        let cmd = line.split(" #").next().unwrap().trim();
        if !in_sh || cmd.is_empty() || cmd.starts_with("cargo ") || cmd.starts_with("bash .ci") {
            continue;
        }
        let mut words: Vec<String> = cmd.split(' ').map(str::to_string).collect();
        for i in 1..words.len() {
            match words[i - 1].as_str() {
                "--seeds" => words[i] = "2".into(),
                "--trials" => words[i] = "3".into(),
                _ => {}
            }
        }
        script.push_str(&words.join(" "));
        script.push('\n');
    }
    script
}

/// The README's commands work as written (in their quick forms), from a fresh directory.
#[test]
fn the_readme_s_commands_run() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    // The two set-up commands, exactly.
    assert!(readme.contains("```sh\ncargo run --release -- reproduce\n```"));
    assert!(readme.contains("```sh\nbash .ci/setup && cargo test --release\n```"));
    let script = readme_script(&readme);
    for needed in [
        "standup reproduce --quick",
        "standup train ",
        "standup table ",
        "standup plot ",
        "standup replay ",
        "standup evaluate ",
        "standup config ",
        "standup sweep ",
        "standup merge ",
    ] {
        assert!(script.contains(needed), "the README shows no `{needed}`");
    }
    let dir = tempfile::tempdir().unwrap();
    // The commands run from the repository's root: its example files and fixtures are there.
    for d in ["examples", "tests"] {
        std::os::unix::fs::symlink(root().join(d), dir.path().join(d)).unwrap();
    }
    let bin = Path::new(env!("CARGO_BIN_EXE_standup")).parent().unwrap();
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let o = std::process::Command::new("bash")
        .args(["-euo", "pipefail", "-c", &script])
        .current_dir(dir.path())
        .env("PATH", path)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "the README's commands failed:\n{script}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for made in [
        "results/reproduce-quick/reproduce.md",
        "results/h/runs.jsonl",
        "results/h/plots",
        "strip.svg",
        "motion.svg",
        "traj.csv",
        "plain.toml",
        "results/plain/runs.jsonl",
        "results/sweep/runs.jsonl",
        "results/merged/runs.jsonl",
    ] {
        assert!(dir.path().join(made).exists(), "{made} was not written");
    }
    // The generated report, too, refers only to the repository's documents.
    let report = dir.path().join("results/reproduce-quick/reproduce.md");
    let text = std::fs::read_to_string(&report).unwrap();
    let bad = outside_references(&root().join("docs/results.md"), &text);
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// The longest run of consecutive `///` lines an item's doc comment may have: a doc comment
/// says what an item is and why; measured results and histories live in docs/experiments.md.
const MAX_DOC_LINES: usize = 20;

/// Each run of consecutive `///` lines in `text` longer than `MAX_DOC_LINES`: its first
/// line (1-based) and its length.
fn long_doc_comments(text: &str) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut run: Option<(usize, usize)> = None;
    for (n, line) in text.lines().chain(std::iter::once("")).enumerate() {
        if line.trim_start().starts_with("///") {
            run = Some(run.map_or((n + 1, 1), |(start, len)| (start, len + 1)));
        } else if let Some((start, len)) = run.take() {
            if len > MAX_DOC_LINES {
                out.push((start, len));
            }
        }
    }
    out
}

#[test]
fn the_doc_length_check_counts_runs() {
    let long = "/// a\n".repeat(MAX_DOC_LINES + 1);
    let ok = "/// a\n".repeat(MAX_DOC_LINES);
    assert_eq!(
        long_doc_comments(&format!("fn f() {{}}\n{long}fn g() {{}}\n")),
        vec![(2, 21)]
    );
    assert!(long_doc_comments(&format!("{ok}fn f() {{}}\n{ok}")).is_empty());
    assert!(long_doc_comments(&"//! a\n".repeat(50)).is_empty());
}

#[test]
fn item_doc_comments_are_short() {
    let mut files = Vec::new();
    walk(&root().join("src"), &mut files);
    files.retain(|p| p.extension().is_some_and(|x| x == "rs"));
    files.sort();
    let mut bad = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        for (line, len) in long_doc_comments(&text) {
            let rel = file.strip_prefix(root()).unwrap_or(file);
            bad.push(format!("{}:{line}: {len} lines of `///`", rel.display()));
        }
    }
    assert!(
        bad.is_empty(),
        "doc comments over {MAX_DOC_LINES} lines (keep what and why; move results to \
         docs/experiments.md):\n{}",
        bad.join("\n")
    );
}

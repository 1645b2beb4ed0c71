//! The module graph has no cycles.
//!
//! Read from the sources: every `crate::…` path (in `use` lines, brace groups included, and
//! inline) and every `super::…` path in `src/**/*.rs`, with whole-line comments left out (a
//! doc link is not a dependency). Granularity: siblings, at every level. A reference from
//! module `a::b::c` to `a::d::e` is an edge `a::b → a::d` between the children of `a`; one
//! from `x::…` to `y::…` an edge `x → y` between top-level modules. A module and its own
//! descendants may use each other (a parent names its children; a child uses its parent's
//! items). `#[cfg(test)]` code counts like any other.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A module path below the crate root (`["task", "hierarchical", "upper"]`).
type ModPath = Vec<String>;

/// Every `.rs` file under `dir`.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The module a file under `src` is (`None` for the crate roots).
fn module_of(src: &Path, file: &Path) -> Option<ModPath> {
    let rel = file.strip_prefix(src).unwrap().with_extension("");
    let mut parts: ModPath = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if parts == ["lib"] || parts == ["main"] {
        return None;
    }
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    Some(parts)
}

/// The text with whole-line comments (`//`, `///`, `//!`) left out.
fn code_of(text: &str) -> String {
    text.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// The paths of a use tree or a plain path at the start of `s` (`a::b`, `{a::{self, b}, c}`):
/// each a list of segments.
fn paths_at(s: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let mut prefix = Vec::new();
    tree(s.trim_start(), &mut prefix, &mut out);
    out
}

/// Parse one use tree at the start of `s` below `prefix`, pushing its paths; returns the rest.
fn tree<'a>(mut s: &'a str, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) -> &'a str {
    let depth = prefix.len();
    loop {
        s = s.trim_start();
        if let Some(rest) = s.strip_prefix('{') {
            s = rest;
            loop {
                s = tree(s, prefix, out).trim_start();
                if let Some(rest) = s.strip_prefix(',') {
                    s = rest;
                    if s.trim_start().starts_with('}') {
                        s = s.trim_start();
                    } else {
                        continue;
                    }
                }
                if let Some(rest) = s.strip_prefix('}') {
                    s = rest;
                }
                break;
            }
            prefix.truncate(depth);
            return s;
        }
        let end = s.find(|c: char| !is_ident(c)).unwrap_or(s.len());
        if end == 0 {
            // `*` or the end of the path.
            if !prefix.is_empty() {
                out.push(prefix.clone());
            }
            prefix.truncate(depth);
            return s.trim_start_matches('*');
        }
        let seg = &s[..end];
        if seg != "self" {
            prefix.push(seg.to_string());
        }
        s = &s[end..];
        match s.strip_prefix("::") {
            Some(rest) => s = rest,
            None => {
                out.push(prefix.clone());
                prefix.truncate(depth);
                return s;
            }
        }
    }
}

/// The module paths `code` (of module `me`) refers to, each cut to the longest known module.
fn references(code: &str, me: &[String], known: &BTreeSet<ModPath>) -> Vec<ModPath> {
    let mut out = Vec::new();
    for (key, base) in [
        ("crate::", Vec::new()),
        ("super::", me[..me.len() - 1].to_vec()),
    ] {
        let mut from = 0;
        while let Some(i) = code[from..].find(key) {
            let at = from + i;
            from = at + key.len();
            if code[..at].chars().next_back().is_some_and(is_ident) {
                continue;
            }
            for p in paths_at(&code[from..]) {
                let mut full = base.clone();
                full.extend(p);
                while !full.is_empty() && !known.contains(&full) {
                    full.pop();
                }
                if !full.is_empty() {
                    out.push(full);
                }
            }
        }
    }
    out
}

/// The first cycle of `edges`, if any, as a list of nodes ending where it started.
fn find_cycle(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    // 0 unseen, 1 on the stack, 2 done.
    fn visit(
        n: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(n.to_string(), 1);
        stack.push(n.to_string());
        for m in edges.get(n).into_iter().flatten() {
            match state.get(m.as_str()).copied().unwrap_or(0) {
                1 => {
                    let i = stack.iter().position(|s| s == m).unwrap();
                    let mut c = stack[i..].to_vec();
                    c.push(m.clone());
                    return Some(c);
                }
                0 => {
                    if let Some(c) = visit(m, edges, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in edges.keys() {
        if state.get(n.as_str()).copied().unwrap_or(0) == 0 {
            let mut stack = Vec::new();
            if let Some(c) = visit(n, edges, &mut state, &mut stack) {
                return Some(c);
            }
        }
    }
    None
}

/// Edges between siblings, grouped by their parent (`""` for the top level), with one
/// example reference per edge.
fn sibling_edges(src: &Path) -> BTreeMap<String, BTreeMap<String, BTreeSet<String>>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let mods: Vec<(ModPath, PathBuf)> = files
        .into_iter()
        .filter_map(|f| module_of(src, &f).map(|m| (m, f)))
        .collect();
    let known: BTreeSet<ModPath> = mods.iter().map(|(m, _)| m.clone()).collect();
    let mut graph: BTreeMap<String, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for (me, file) in &mods {
        let code = code_of(&std::fs::read_to_string(file).unwrap());
        for to in references(&code, me, &known) {
            let k = me.iter().zip(&to).take_while(|(a, b)| a == b).count();
            if k == me.len() || k == to.len() {
                continue; // an ancestor or a descendant
            }
            graph
                .entry(me[..k].join("::"))
                .or_default()
                .entry(me[..=k].join("::"))
                .or_default()
                .insert(to[..=k].join("::"));
        }
    }
    graph
}

#[test]
fn the_modules_form_no_cycle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let graph = sibling_edges(&src);
    // The reader sees the dependencies it has to: the configuration names every task's
    // parameters, the driver uses the configuration.
    let top = &graph[""];
    assert!(top["config"].contains("task"), "{:?}", top["config"]);
    assert!(top["train"].contains("config"), "{:?}", top["train"]);
    let cli = &graph["cli"];
    assert!(cli["cli::simulate"].contains("cli::args"), "{cli:?}");
    for (parent, edges) in &graph {
        if let Some(c) = find_cycle(edges) {
            panic!(
                "a cycle among the children of `{}`: {}",
                if parent.is_empty() { "crate" } else { parent },
                c.join(" → ")
            );
        }
    }
}

#[test]
fn the_reader_of_paths_sees_groups_and_cycles() {
    let p = paths_at("{learner::{self, Hyper}, task::Task, rng::*};");
    assert_eq!(
        p,
        vec![
            vec!["learner".to_string()],
            vec!["learner".into(), "Hyper".into()],
            vec!["task".into(), "Task".into()],
            vec!["rng".into()],
        ]
    );
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    edges.entry("a".into()).or_default().insert("b".into());
    edges.entry("b".into()).or_default().insert("c".into());
    assert_eq!(find_cycle(&edges), None);
    edges.entry("c".into()).or_default().insert("a".into());
    assert_eq!(
        find_cycle(&edges),
        Some(vec!["a".into(), "b".into(), "c".into(), "a".into()])
    );
    let known: BTreeSet<ModPath> = [vec!["a".to_string()], vec!["b".into(), "c".into()]]
        .into_iter()
        .collect();
    let me = vec!["b".to_string(), "d".to_string()];
    let code = "use crate::a::X;\n// crate::zzz\nfn f() { super::c::g(); crate::b::c::h(); }";
    assert_eq!(
        references(&code_of(code), &me, &known),
        vec![
            vec!["a".to_string()],
            vec!["b".into(), "c".into()],
            vec!["b".into(), "c".into()]
        ]
    );
}

/// docs/layout.md names only paths that exist, and every top-level module of `src/`.
#[test]
fn the_layout_document_matches_the_tree() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let doc = std::fs::read_to_string(root.join("docs/layout.md")).unwrap();
    let named: Vec<&str> = doc
        .split('`')
        .skip(1)
        .step_by(2)
        .filter(|p| p.starts_with("src/") || p.starts_with("tests/") || p.starts_with("shaders/"))
        .collect();
    for p in &named {
        assert!(
            root.join(p).exists(),
            "docs/layout.md names `{p}`, which does not exist"
        );
    }
    let mut missing = Vec::new();
    for e in std::fs::read_dir(root.join("src")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        let path = if name.ends_with(".rs") {
            format!("src/{name}")
        } else {
            format!("src/{name}/")
        };
        if ["src/lib.rs", "src/main.rs", "src/fonts/"].contains(&path.as_str()) {
            continue;
        }
        if !named.iter().any(|p| *p == path || p.starts_with(&path)) {
            missing.push(path);
        }
    }
    assert!(
        missing.is_empty(),
        "docs/layout.md does not place {missing:?}"
    );
}

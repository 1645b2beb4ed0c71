//! `standup reproduce`: the paper's experiments with its numbers of runs and trials, and the
//! Table 3 comparison (docs/cli.md).
//!
//! Experiment 1 (`plain`, 15 runs × 2000 trials) and Experiment 2 (`hierarchical`, 13 runs ×
//! 300 trials), optionally the fixed-grid baseline (`grid`), each trained with the committed
//! defaults into `OUT/TASK/` (runs.jsonl, trials.jsonl, table.md, policies/), then summarised
//! side by side with the paper's figures into `OUT/reproduce.md`. The best and the median run
//! of each experiment are replayed and drawn into `OUT/TASK/pictures/`, with the learning
//! curves. Running the command again resumes: learner-runs already recorded are skipped.
//!
//! `--extended` adds the rows beyond the paper, on the same seeds: `hierarchical-learned`
//! (sub-goals chosen by a Q(λ) upper level, 750 trials) against `hierarchical` with the fixed
//! sub-goals over the same 750 trials, and plain and hierarchical with centre and shape
//! learning of the basis functions (docs/model.md §4.3) at [`SHAPE_RATES`].

use crate::cli::train::{self, TrainArgs};
use crate::config::TaskKind;
use crate::report::{self, Group};
use crate::results::{self, RunRecord};
use crate::train::BackendChoice;
use clap::Args;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Flags of `standup reproduce`.
#[derive(Debug, Clone, Args)]
pub struct ReproduceArgs {
    /// Output directory (default results/reproduce, or results/reproduce-quick with --quick).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Backend: auto | cpu | gpu.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto, hide_possible_values = true)]
    pub backend: BackendChoice,
    /// Let --backend gpu or auto take a software adapter (device type Cpu, e.g. Mesa's
    /// lavapipe), which they refuse otherwise.
    #[arg(long)]
    pub allow_software_adapter: bool,
    /// CPU worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Seeds of every experiment instead of the paper's 15 and 13 runs (seeds 0..15, 0..13):
    /// a range A..B, a count N (0..N) or a list 1,5,9.
    #[arg(long)]
    pub seeds: Option<String>,
    /// Add the fixed-grid baseline of docs/model.md §7.
    #[arg(long)]
    pub with_grid: bool,
    /// Trial budget of the fixed-grid baseline (the paper reports about 8,000 trials).
    #[arg(long, default_value_t = 2000)]
    pub grid_trials: u32,
    /// A small version for a first look: 4 runs per experiment, short budgets.
    #[arg(long)]
    pub quick: bool,
    /// Add the rows beyond the paper: a learned upper level, and centre/shape learning.
    #[arg(long)]
    pub extended: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

/// Centre and width learning rates (η_c, η_M) of the extended rows.
pub const SHAPE_RATES: (f32, f32) = (0.01, 0.01);

/// What the paper says of an experiment's runs.
#[derive(Debug, Clone, Copy)]
enum PaperRuns {
    /// (successes, runs).
    Known(usize, usize),
    /// Reported, but the figures are lost.
    Lost,
    /// Not in the paper (the rows beyond it).
    Absent,
}

/// One experiment of the comparison, with the paper's figures (the paper's Table 3, docs/model.md §8).
struct Experiment {
    task: TaskKind,
    /// Directory under `--out` (the task's name for the paper's rows).
    dir: &'static str,
    /// `--set` overrides of the task's defaults.
    sets: Vec<String>,
    label: &'static str,
    runs: u32,
    /// The seeds of its runs (0..runs unless `--seeds` names others).
    seeds: Vec<u32>,
    trials: u32,
    /// The paper's runs and successes.
    paper_runs: PaperRuns,
    paper_trials: &'static str,
    paper_units: &'static str,
    paper_time: &'static str,
}

fn experiments(a: &ReproduceArgs, seeds: Option<&[u32]>) -> Vec<Experiment> {
    let mut v = vec![
        Experiment {
            task: TaskKind::Plain,
            dir: "plain",
            sets: Vec::new(),
            label: "Exp. 1: plain",
            runs: 15,
            seeds: Vec::new(),
            trials: 2000,
            paper_runs: PaperRuns::Known(5, 15),
            paper_trials: "≈800",
            paper_units: "critic 261",
            paper_time: "≈1 h (SGI)",
        },
        Experiment {
            task: TaskKind::Hierarchical,
            dir: "hierarchical",
            sets: Vec::new(),
            label: "Exp. 2: hierarchical",
            runs: 13,
            seeds: Vec::new(),
            trials: 300,
            paper_runs: PaperRuns::Known(5, 13),
            paper_trials: "≈110",
            paper_units: "25/46, ?/46, 84/150",
            paper_time: "lost",
        },
    ];
    if a.with_grid {
        v.push(Experiment {
            task: TaskKind::Grid,
            dir: "grid",
            sets: Vec::new(),
            label: "fixed grid (docs/model.md §7)",
            runs: 15,
            seeds: Vec::new(),
            trials: a.grid_trials,
            paper_runs: PaperRuns::Lost,
            paper_trials: "≈8,000",
            paper_units: "13,230 (fixed)",
            paper_time: "≈9 h (SGI)",
        });
    }
    if a.extended {
        let (c, m) = SHAPE_RATES;
        let shape = vec![format!("learner.eta_c={c}"), format!("learner.eta_m={m}")];
        v.extend([
            Experiment {
                task: TaskKind::HierarchicalLearned,
                dir: "hierarchical-learned",
                sets: Vec::new(),
                label: "learned sub-goals (Q(λ) upper level)",
                runs: 13,
                seeds: Vec::new(),
                trials: 750,
                paper_runs: PaperRuns::Absent,
                paper_trials: "≈750 (journal follow-up)",
                paper_units: "—",
                paper_time: "—",
            },
            Experiment {
                task: TaskKind::Hierarchical,
                dir: "hierarchical-750",
                sets: Vec::new(),
                label: "fixed sub-goals, 750 trials",
                runs: 13,
                seeds: Vec::new(),
                trials: 750,
                paper_runs: PaperRuns::Absent,
                paper_trials: "—",
                paper_units: "—",
                paper_time: "—",
            },
            Experiment {
                task: TaskKind::Plain,
                dir: "plain-shape",
                sets: shape.clone(),
                label: "plain + centre/shape learning",
                runs: 15,
                seeds: Vec::new(),
                trials: 2000,
                paper_runs: PaperRuns::Absent,
                paper_trials: "—",
                paper_units: "—",
                paper_time: "—",
            },
            Experiment {
                task: TaskKind::Hierarchical,
                dir: "hierarchical-shape",
                sets: shape,
                label: "hierarchical + centre/shape learning",
                runs: 13,
                seeds: Vec::new(),
                trials: 300,
                paper_runs: PaperRuns::Absent,
                paper_trials: "—",
                paper_units: "—",
                paper_time: "—",
            },
        ]);
    }
    for e in &mut v {
        if a.quick {
            e.runs = 4;
            e.trials = match e.task {
                TaskKind::Plain => 30,
                TaskKind::Hierarchical | TaskKind::HierarchicalLearned => 20,
                _ => 10,
            };
        }
        e.seeds = (0..e.runs).collect();
        if let Some(s) = seeds {
            e.seeds = s.to_vec();
            e.runs = s.len() as u32;
        }
    }
    v
}

/// What one experiment gave.
struct Outcome {
    group: Option<Group>,
    wall_seconds: f64,
    pictures: Vec<PathBuf>,
    /// Lines under the table (the plans a learned upper level settled on).
    notes: Vec<String>,
}

/// The greedy plans the runs' upper levels ended with, most common first.
fn settled_plans(label: &str, records: &[RunRecord]) -> Option<String> {
    // (plan, runs, of which had a successful trial, of which learned)
    let mut counts: Vec<(String, usize, usize, usize)> = Vec::new();
    for r in records {
        let Some(u) = &r.upper else { continue };
        let text = u
            .subgoals_deg
            .iter()
            .map(|g| format!("({:.0}°, {:.0}°, {:.0}°)", g[0], g[1], g[2]))
            .collect::<Vec<_>>()
            .join(" → ");
        let won = r.success as usize;
        let learned = (r.learned == Some(true)) as usize;
        match counts.iter_mut().find(|(t, ..)| *t == text) {
            Some((_, n, w, l)) => (*n, *w, *l) = (*n + 1, *w + won, *l + learned),
            None => counts.push((text, 1, won, learned)),
        }
    }
    if counts.is_empty() {
        return None;
    }
    counts.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let list: Vec<String> = counts
        .iter()
        .map(|(t, n, w, l)| {
            let runs = if *n == 1 { "run" } else { "runs" };
            format!("{t} → upright: {n} {runs} ({w} with a successful trial, {l} learned)")
        })
        .collect();
    Some(format!(
        "{label}, sub-goals 1 and 2 the upper level settled on (greedy at the end): {}.",
        list.join("; ")
    ))
}

/// Run `standup reproduce`.
pub fn run(a: &ReproduceArgs) -> crate::Result<()> {
    crate::population::cpu::check_threads(a.threads)?;
    let seeds = a
        .seeds
        .as_deref()
        .map(crate::config::parse_seeds)
        .transpose()?;
    if a.grid_trials == 0 {
        return Err(crate::Error::bad("--grid-trials 0: must be ≥ 1"));
    }
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from(if a.quick {
            "results/reproduce-quick"
        } else {
            "results/reproduce"
        })
    });
    std::fs::create_dir_all(&out)
        .map_err(|err| crate::Error::bad(format!("--out {}: {err}", out.display())))?;
    // One reproduce per directory; each experiment's train also locks its own folder.
    let _lock = crate::lock::DirLock::acquire(&out)?;
    let exps = experiments(a, seeds.as_deref());
    let mut outcomes = Vec::new();
    for e in &exps {
        let dir = out.join(e.dir);
        if !a.quiet {
            eprintln!(
                "standup reproduce: {} — {} runs × {} trials into {}",
                e.label,
                e.runs,
                e.trials,
                dir.display()
            );
        }
        let resume = dir.join("runs.jsonl").exists();
        let hash = train::run_beside_other_configurations(&TrainArgs {
            task: e.task,
            out: dir.clone(),
            // As given (a range stays a range), or the experiment's own count.
            seeds: Some(a.seeds.clone().unwrap_or_else(|| format!("0..{}", e.runs))),
            learners: None,
            trials: Some(e.trials),
            backend: a.backend,
            allow_software_adapter: a.allow_software_adapter,
            threads: a.threads,
            gpu_tail: None,
            slots: None,
            config: None,
            sets: e.sets.clone(),
            resume,
            quiet: a.quiet,
            log_trials: true,
            save_policies: true,
            trace: None,
            trace_trials: None,
        })?;
        let seeds: std::collections::HashSet<u32> = e.seeds.iter().copied().collect();
        let records: Vec<RunRecord> = results::read_records(&dir.join("runs.jsonl"))?
            .into_iter()
            // Only this configuration's runs: a directory kept from earlier defaults also holds
            // runs of other configurations.
            .filter(|r| {
                r.config_hash == hash && seeds.contains(&r.seed) && budget(r) == Some(e.trials)
            })
            .collect();
        let group = report::summarise(&records, &[])?.into_iter().next();
        let pictures = pictures(&dir, &records)?;
        let mut notes: Vec<String> = settled_plans(e.label, &records).into_iter().collect();
        if !records.iter().any(|r| r.learned == Some(true)) {
            // The runs' own threshold (every run of one experiment shares its schedule).
            let fraction = records
                .first()
                .and_then(|r| r.params["schedule"]["learned_fraction"].as_f64())
                .unwrap_or(crate::learner::Schedule::default().learned_fraction as f64);
            let strip = match nearest(&records) {
                Some(r) => format!(
                    "the film strip shows the greedy policy that came nearest ({}, labelled \
                     \"did not stand up\" where it fell)",
                    r.run_id
                ),
                None => "no run has a saved policy to draw".into(),
            };
            notes.push(format!(
                "{}: no run learned (no greedy policy stood from x(0) and from {:.0} % of the \
                 starts); {strip}; the pictures and learning curves are in {}.",
                e.label,
                100.0 * fraction,
                dir.join("pictures").display()
            ));
        }
        outcomes.push(Outcome {
            group,
            // The time of the commands that recorded these runs, this one and earlier ones.
            wall_seconds: report::recorded_wall_seconds(&records),
            pictures,
            notes,
        });
    }
    let text = comparison(&exps, &outcomes);
    crate::atomic_write::write_atomic(&out.join("reproduce.md"), &text)?;
    out!("{text}");
    Ok(())
}

/// The trial budget a record ran under.
fn budget(r: &RunRecord) -> Option<u32> {
    r.params["schedule"]["trials"]
        .as_u64()
        .and_then(|t| u32::try_from(t).ok())
}

/// The best learned run (fewest trials to learned) and the median learned run, replayed and
/// drawn, with the learning curves of the experiment. When no run learned, the run whose
/// greedy policy came nearest ([`nearest`]) is drawn, so that a user sees what the robot does.
fn pictures(dir: &Path, records: &[RunRecord]) -> crate::Result<Vec<PathBuf>> {
    let mut ok: Vec<&RunRecord> = records.iter().filter(|r| r.learned == Some(true)).collect();
    ok.sort_by_key(|r| (r.trials_to_learned, r.seed));
    let mut chosen: Vec<&RunRecord> = Vec::new();
    if let Some(best) = ok.first() {
        chosen.push(best);
        let median = ok[(ok.len() - 1) / 2];
        if median.run_id != best.run_id {
            chosen.push(median);
        }
    } else {
        chosen.extend(nearest(records));
    }
    let pics = dir.join("pictures");
    let mut paths = Vec::new();
    for r in chosen {
        paths.extend(crate::plot::write_run_pictures(dir, &r.run_id, &pics)?);
    }
    if !records.is_empty() {
        paths.extend(crate::plot::write_learning_curves(dir, &pics)?);
    }
    Ok(paths)
}

/// Of runs none of which learned, the one whose final greedy policy came nearest: it stood
/// from x(0), then the largest share of evaluation starts that stood, then the longest
/// noise-free trial, then the highest head; only runs with a saved policy (`final_eval`).
fn nearest(records: &[RunRecord]) -> Option<&RunRecord> {
    let key = |r: &RunRecord| {
        let e = r.final_eval.as_ref().map_or(0.0, |e| e.seconds);
        (
            r.stands_from_x0 == Some(true),
            r.stand_fraction.unwrap_or(0.0),
            e,
            r.best_head.unwrap_or(0.0),
        )
    };
    records
        .iter()
        .filter(|r| r.final_eval.is_some())
        .max_by(|a, b| {
            let (ka, kb) = (key(a), key(b));
            ka.0.cmp(&kb.0)
                .then(ka.1.total_cmp(&kb.1))
                .then(ka.2.total_cmp(&kb.2))
                .then(ka.3.total_cmp(&kb.3))
                .then(b.seed.cmp(&a.seed))
        })
}

/// The Table 3 comparison, Markdown.
fn comparison(exps: &[Experiment], outcomes: &[Outcome]) -> String {
    let mut s = String::new();
    s.push_str("# standup reproduce: Morimoto & Doya (1998), Table 3\n\n");
    s.push_str(
        "| experiment | source | runs | learned (Wilson 95%) | trials to learned: median [IQR] \
         | a successful trial | rate (Wilson 95%) | trials to success: median [IQR] | units per \
         network: mean (min–max) | time |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for (e, o) in exps.iter().zip(outcomes) {
        let (runs, succ, rate) = match e.paper_runs {
            PaperRuns::Known(k, n) => {
                let (lo, hi) = report::wilson(k, n);
                (
                    n.to_string(),
                    k.to_string(),
                    format!("{:.2} ({lo:.2}–{hi:.2})", k as f64 / n as f64),
                )
            }
            PaperRuns::Absent => ("—".into(), "—".into(), "—".into()),
            PaperRuns::Lost => ("lost".into(), "lost".into(), "—".into()),
        };
        let _ = writeln!(
            s,
            "| {} | paper | {runs} | — | — | {succ} | {rate} | {} | {} | {} |",
            e.label, e.paper_trials, e.paper_units, e.paper_time
        );
        match &o.group {
            Some(g) => {
                let _ = writeln!(
                    s,
                    "| {} | standup | {} | {} | {} | {} | {} | {} | {} | {:.0} s wall |",
                    e.label,
                    g.runs,
                    report::learned_text(g),
                    report::learned_trials_text(g),
                    g.successes,
                    report::rate_text(g),
                    report::trials_text(g),
                    report::units_text(&g.units),
                    o.wall_seconds
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| {} | standup | 0 | — | — | — | — | — | — | {:.0} s wall |",
                    e.label, o.wall_seconds
                );
            }
        }
    }
    s.push_str("\nBudgets: ");
    let budgets: Vec<String> = exps
        .iter()
        .map(|e| format!("{} {} runs × {} trials", e.dir, e.runs, e.trials))
        .collect();
    s.push_str(&budgets.join("; "));
    s.push_str(
        ". Two readings of a run: it *learned* when, at a greedy evaluation (exploration and \
         learning off, every `schedule.eval_every` trials and at the end), its policy stood \
         from x(0) and from at least `schedule.learned_fraction` of x(0) and the perturbed \
         starts; it had *a successful trial* (the paper's count) when one training trial, \
         exploration on, met the success rule within the budget.\n",
    );
    // How near the runs came: a hold of the success's length in some trial, whether or not
    // that trial ended standing (the runs.jsonl fields longest_hold and best_head).
    let near: Vec<String> = exps
        .iter()
        .zip(outcomes)
        .filter_map(|(e, o)| {
            let g = o.group.as_ref()?;
            Some(format!(
                "{} {}/{} (best head, median over runs: {:.2} m)",
                e.dir, g.held?, g.runs, g.best_head_median?
            ))
        })
        .collect();
    if !near.is_empty() {
        s.push_str(
            "Runs whose head stayed at standing height as long as a success asks, in some trial: ",
        );
        s.push_str(&near.join("; "));
        s.push_str(".\n");
    }
    for n in outcomes.iter().flat_map(|o| o.notes.iter()) {
        s.push('\n');
        s.push_str(n);
        s.push('\n');
    }
    let pics: Vec<String> = outcomes
        .iter()
        .flat_map(|o| o.pictures.iter())
        .filter(|p| p.extension().is_some_and(|x| x == "svg"))
        .map(|p| format!("- {}", p.display()))
        .collect();
    if !pics.is_empty() {
        s.push_str("\nPictures:\n");
        s.push_str(&pics.join("\n"));
        s.push('\n');
    }
    s
}

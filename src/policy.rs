//! Saved policies (`standup train --save-policies`): the final networks of one learner-run in
//! `DIR/policies/RUN_ID.policy`, with what is needed to rebuild and replay it.
//!
//! The file is little-endian binary:
//!
//! ```text
//! magic "STANDUPP" (8 bytes) | format version (u32) | header length H (u32)
//! | header: H bytes of JSON (PolicyHeader)
//! | per network, in header order, unit-major: centres (units × dim f32) | μ (units × dim f32)
//!   | weights (units × n_out f32)
//! | FNV-1a 64 of every byte before it (u64)
//! ```
//!
//! Only the active units are stored, as their exact f32 bits, so a replay evaluates exactly the
//! networks the run ended with. A file of another format version, a truncated or a damaged
//! one is refused with a message naming the file and what is wrong. Version history:
//! 1 — the first format.

use crate::evaluate::Evaluation;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The first bytes of a policy file.
pub(crate) const MAGIC: &[u8; 8] = b"STANDUPP";
/// The format version this program writes and reads.
pub(crate) const FORMAT_VERSION: u32 = 1;
/// Bytes before the header: magic, version, header length.
const PREFIX: usize = 16;

/// Sizes of one saved network.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetworkInfo {
    /// `critic`, `actor`, or `critic1`, `actor1`, ... for hierarchical runs.
    pub name: String,
    /// Input dimension.
    pub dim: u32,
    /// Outputs (1 for a critic).
    pub n_out: u32,
    /// Bit i set: input i is periodic (see [`crate::gsbf::Shape::periodic`]).
    pub periodic: u32,
    /// Active units.
    pub units: u32,
}

impl NetworkInfo {
    /// The f32 values the network stores, `units · (2 · dim + n_out)`; None when that does not
    /// fit in a u64 (a damaged or crafted header).
    fn floats(&self) -> Option<u64> {
        let per_unit = (2 * self.dim as u64).checked_add(self.n_out as u64)?;
        (self.units as u64).checked_mul(per_unit)
    }
}

/// Everything in a policy file except the network contents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyHeader {
    /// The run id (as in `runs.jsonl`).
    pub run_id: String,
    /// Task name.
    pub task: String,
    /// Seed.
    pub seed: u32,
    /// Hash of `params`.
    pub config_hash: String,
    /// The run record's `params`: every hyperparameter and plant parameter used.
    pub params: serde_json::Value,
    /// Version of the program that wrote the file.
    pub version: String,
    /// Trials the run had finished.
    pub trials: u32,
    /// The trial index the evaluation trial starts as (it sets the initial state of tasks with
    /// random starts).
    pub eval_trial: u32,
    /// The sub-goal postures (θs1, θs2, θsp) in rad, in order (hierarchical runs; empty else).
    pub subgoals: Vec<[f32; 3]>,
    /// Task `hierarchical-learned`: the upper level's greedy plan (candidate indices) that
    /// the evaluation followed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan: Option<crate::task::hierarchical::upper::Plan>,
    /// The networks, critic 2p and actor 2p + 1 of pair p.
    pub networks: Vec<NetworkInfo>,
    /// The noise-free evaluation trial with these networks, at the end of training.
    pub evaluation: Evaluation,
}

/// One network's contents, in the input-major order of a network region of capacity
/// `units` (`crate::gsbf`): input i of unit u at `i · units + u`. The file stores them
/// unit-major; `Policy::to_bytes` and [`Policy::from_bytes`] transpose.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkData {
    /// Centres, dim × units.
    pub centres: Vec<f32>,
    /// Inverse widths μ, dim × units.
    pub mu: Vec<f32>,
    /// Output weights, n_out × units.
    pub weights: Vec<f32>,
}

/// `units × n` values in unit-major order from `n × units` input-major ones, or back (the
/// same function with the two counts swapped).
fn transpose(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    if v.is_empty() {
        return Vec::new();
    }
    (0..cols)
        .flat_map(|c| (0..rows).map(move |r| v[r * cols + c]))
        .collect()
}

/// A saved policy: header and networks.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    /// Metadata, layout and the recorded evaluation.
    pub header: PolicyHeader,
    /// Contents, in the order of `header.networks`.
    pub networks: Vec<NetworkData>,
}

/// `DIR/policies/RUN_ID.policy`.
pub fn policy_path(dir: &Path, run_id: &str) -> PathBuf {
    dir.join("policies").join(format!("{run_id}.policy"))
}

fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

impl Policy {
    /// The file's bytes.
    pub(crate) fn to_bytes(&self) -> crate::Result<Vec<u8>> {
        let header = serde_json::to_vec(&self.header).map_err(|e| anyhow::anyhow!(e))?;
        let mut out = Vec::with_capacity(PREFIX + header.len() + 8);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        out.extend_from_slice(&header);
        for (info, n) in self.header.networks.iter().zip(&self.networks) {
            let (u, d, o) = (info.units as usize, info.dim as usize, info.n_out as usize);
            assert!(
                n.centres.len() == u * d && n.mu.len() == u * d && n.weights.len() == u * o,
                "network {} does not match its header",
                info.name
            );
            let unit_major = transpose(&n.centres, d, u)
                .into_iter()
                .chain(transpose(&n.mu, d, u))
                .chain(transpose(&n.weights, o, u));
            for v in unit_major {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        let sum = fnv1a64(&out);
        out.extend_from_slice(&sum.to_le_bytes());
        Ok(out)
    }

    /// Parse a file's bytes; `name` is used in messages.
    pub fn from_bytes(bytes: &[u8], name: &str) -> crate::Result<Policy> {
        let bad = |m: String| crate::Error::bad(format!("policy file {name}: {m}"));
        if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
            if bytes.len() < MAGIC.len() && MAGIC.starts_with(bytes) {
                return Err(bad(format!("truncated ({} bytes)", bytes.len())));
            }
            return Err(bad("not a standup policy file (no STANDUPP header)".into()));
        }
        if bytes.len() < PREFIX {
            return Err(bad(format!(
                "truncated ({} bytes; the fixed header alone is {PREFIX})",
                bytes.len()
            )));
        }
        let word = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().expect("4 bytes"));
        let version = word(8);
        if version != FORMAT_VERSION {
            let which = if version < FORMAT_VERSION {
                "an older"
            } else {
                "a newer"
            };
            return Err(bad(format!(
                "format version {version} ({which} format); this standup ({}) reads version \
                 {FORMAT_VERSION} only: replay it with the standup that wrote it, or train \
                 again with --save-policies",
                env!("CARGO_PKG_VERSION")
            )));
        }
        let hlen = word(12) as usize;
        let hend = PREFIX
            .checked_add(hlen)
            .filter(|&e| e <= bytes.len())
            .ok_or_else(|| {
                bad(format!(
                    "truncated ({} bytes; its header alone needs {})",
                    bytes.len(),
                    PREFIX as u64 + hlen as u64
                ))
            })?;
        let header: PolicyHeader = serde_json::from_slice(&bytes[PREFIX..hend])
            .map_err(|e| bad(format!("unreadable header: {e}")))?;
        // Checked: a header's sizes are read from the file, and sizes that wrapped could pass
        // the length and checksum checks below with networks the file does not hold.
        let announced = header
            .networks
            .iter()
            .try_fold(0u64, |sum, n| sum.checked_add(n.floats()?))
            .and_then(|floats| floats.checked_mul(4))
            .and_then(|b| b.checked_add(hend as u64 + 8));
        let Some(expected) = announced else {
            let sizes: Vec<String> = header
                .networks
                .iter()
                .map(|n| format!("{} {} × (2 · {} + {})", n.name, n.units, n.dim, n.n_out))
                .collect();
            return Err(bad(format!(
                "damaged: its header announces networks of units × (2 · dim + outputs) floats \
                 beyond any file size ({})",
                sizes.join(", ")
            )));
        };
        if (bytes.len() as u64) < expected {
            return Err(bad(format!(
                "truncated ({} bytes; its header announces {expected})",
                bytes.len()
            )));
        }
        if bytes.len() as u64 > expected {
            return Err(bad(format!(
                "damaged: {} bytes where its header announces {expected}",
                bytes.len()
            )));
        }
        let expected = bytes.len();
        let stored = u64::from_le_bytes(bytes[expected - 8..].try_into().expect("8 bytes"));
        if fnv1a64(&bytes[..expected - 8]) != stored {
            return Err(bad("damaged (checksum mismatch)".into()));
        }
        let mut pos = hend;
        let mut take = |n: usize| -> Vec<f32> {
            let v = bytes[pos..pos + 4 * n]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                .collect();
            pos += 4 * n;
            v
        };
        let networks = header
            .networks
            .iter()
            .map(|i| {
                let (u, d, o) = (i.units as usize, i.dim as usize, i.n_out as usize);
                NetworkData {
                    centres: transpose(&take(u * d), u, d),
                    mu: transpose(&take(u * d), u, d),
                    weights: transpose(&take(u * o), u, o),
                }
            })
            .collect();
        Ok(Policy { header, networks })
    }

    /// Write to `path` (a temporary file renamed into place; the folder is created).
    pub(crate) fn write(&self, path: &Path) -> crate::Result<()> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| crate::Error::io(dir, e))?;
        }
        crate::atomic_write::write_atomic(path, self.to_bytes()?)
    }

    /// Read and check a policy file.
    pub fn read(path: &Path) -> crate::Result<Policy> {
        let bytes = std::fs::read(path).map_err(|e| {
            crate::Error::bad(format!("policy file {}: cannot read: {e}", path.display()))
        })?;
        Policy::from_bytes(&bytes, &path.display().to_string())
    }
}

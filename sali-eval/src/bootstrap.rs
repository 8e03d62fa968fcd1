//! Paired bootstrap confidence intervals of the difference between two runs scored on the same instructions (an
//! ablation row against its baseline).
//!
//! Resampling unit: by default the episode's **path**, i.e. every instruction of one annotated path is drawn
//! together (R2R gives each path three instructions whose outcomes are correlated); `Unit::Instruction` draws
//! instructions alone. Percentile intervals over `resamples` seeded draws.

use std::collections::BTreeMap;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};
use crate::metrics::ItemScore;

/// What one draw resamples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Unit {
    /// The instructions of one path together (the id without its last `_k`).
    Path,
    /// Each instruction alone.
    Instruction,
}

/// Settings of a bootstrap.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BootstrapConfig {
    /// Draws (at least 2,000 for a 95 % interval that is stable to ~0.005).
    pub resamples: usize,
    /// Two-sided confidence, e.g. 0.95.
    pub confidence: f64,
    /// Resampling unit.
    pub unit: Unit,
    /// Seed of the draws.
    pub seed: u64,
}

impl Default for BootstrapConfig {
    fn default() -> Self {
        Self { resamples: 2000, confidence: 0.95, unit: Unit::Path, seed: 0 }
    }
}

/// The observed mean difference `b − a` and its interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Mean of `metric(b) − metric(a)` over the instructions.
    pub diff: f64,
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

/// The path an instruction id belongs to: everything before its last `_`.
fn path_of(instr_id: &str) -> &str {
    instr_id.rsplit_once('_').map_or(instr_id, |(p, _)| p)
}

/// Paired bootstrap of `metric(b) − metric(a)` over the instructions both runs scored (they must score the same
/// set). `metric` reads one item, e.g. `|s| s.success`.
pub fn paired_difference(
    a: &[ItemScore],
    b: &[ItemScore],
    metric: impl Fn(&ItemScore) -> f64,
    cfg: &BootstrapConfig,
) -> Result<Interval> {
    let bad = |message: String| Err(EvalError::Pairing { message });
    if cfg.resamples == 0 || !(cfg.confidence > 0.0 && cfg.confidence < 1.0) {
        return bad(format!("{} resamples at confidence {}", cfg.resamples, cfg.confidence));
    }
    let by_id: BTreeMap<&str, &ItemScore> = a.iter().map(|s| (s.instr_id.as_str(), s)).collect();
    if by_id.len() != a.len() || a.len() != b.len() {
        return bad(format!("{} and {} items (or repeated ids)", a.len(), b.len()));
    }
    // Per-unit sums of the differences and item counts, in id order (deterministic).
    let mut units: BTreeMap<&str, (f64, usize)> = BTreeMap::new();
    for s in b {
        let Some(base) = by_id.get(s.instr_id.as_str()) else {
            return bad(format!("instruction {} is in one run only", s.instr_id));
        };
        let d = metric(s) - metric(base);
        if !d.is_finite() {
            return bad(format!("instruction {}: difference {d} is not finite", s.instr_id));
        }
        let key = match cfg.unit {
            Unit::Path => path_of(&s.instr_id),
            Unit::Instruction => s.instr_id.as_str(),
        };
        let e = units.entry(key).or_insert((0.0, 0));
        e.0 += d;
        e.1 += 1;
    }
    if units.is_empty() {
        return bad("no items".into());
    }
    let units: Vec<(f64, usize)> = units.into_values().collect();
    let total: f64 = units.iter().map(|u| u.0).sum();
    let count: usize = units.iter().map(|u| u.1).sum();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut draws: Vec<f64> = (0..cfg.resamples)
        .map(|_| {
            let (mut sum, mut n) = (0.0, 0usize);
            for _ in 0..units.len() {
                let u = units[rng.random_range(0..units.len())];
                sum += u.0;
                n += u.1;
            }
            sum / n as f64
        })
        .collect();
    draws.sort_by(f64::total_cmp);
    let tail = (1.0 - cfg.confidence) / 2.0;
    let at = |q: f64| draws[((q * (draws.len() - 1) as f64).round() as usize).min(draws.len() - 1)];
    Ok(Interval { diff: total / count as f64, lo: at(tail), hi: at(1.0 - tail) })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(id: &str, success: f64) -> ItemScore {
        ItemScore {
            instr_id: id.into(),
            scan: "s".into(),
            nav_error: 0.0,
            oracle_error: 0.0,
            trajectory_length: 0.0,
            shortest_path_length: 1.0,
            gt_length: 1.0,
            success,
            oracle_success: success,
            spl: success,
            dtw: 0.0,
            ndtw: 1.0,
            sdtw: success,
            cls: 1.0,
            steps: 1.0,
            action_steps: 1.0,
            rgs: None,
            rgspl: None,
        }
    }

    #[test]
    fn identical_runs_have_a_zero_interval_and_a_clear_gain_excludes_zero() {
        let a: Vec<ItemScore> = (0..60).map(|i| item(&format!("{}_{}", i / 3, i % 3), (i % 2) as f64)).collect();
        let cfg = BootstrapConfig::default();
        let same = paired_difference(&a, &a, |s| s.success, &cfg).expect("same");
        assert_eq!((same.diff, same.lo, same.hi), (0.0, 0.0, 0.0));
        // b succeeds everywhere a failed: +0.5 on average, the interval strictly above 0 and around 0.5.
        let b: Vec<ItemScore> = a.iter().map(|s| item(&s.instr_id, 1.0)).collect();
        let gain = paired_difference(&a, &b, |s| s.success, &cfg).expect("gain");
        assert!((gain.diff - 0.5).abs() < 1e-12);
        assert!(gain.lo > 0.3 && gain.lo <= 0.5 && gain.hi >= 0.5 && gain.hi < 0.7, "{gain:?}");
        // Seeded: the same draws again.
        assert_eq!(paired_difference(&a, &b, |s| s.success, &cfg).expect("again"), gain);
        // Path units are wider than instruction units when a path's instructions move together.
        let per_instr = BootstrapConfig { unit: Unit::Instruction, ..cfg };
        let by_path: Vec<ItemScore> =
            a.iter().map(|s| item(&s.instr_id, (path_of(&s.instr_id).len() % 2) as f64)).collect();
        let w = |i: Interval| i.hi - i.lo;
        let p = paired_difference(&a, &by_path, |s| s.success, &cfg).expect("path");
        let q = paired_difference(&a, &by_path, |s| s.success, &per_instr).expect("instr");
        assert!(w(p) >= w(q) * 0.9, "{p:?} vs {q:?}");
    }

    #[test]
    fn mismatched_runs_are_refused() {
        let a = vec![item("1_0", 1.0), item("1_1", 0.0)];
        let b = vec![item("1_0", 1.0), item("2_0", 0.0)];
        let err = paired_difference(&a, &b, |s| s.success, &BootstrapConfig::default()).expect_err("2_0");
        assert!(err.to_string().contains("2_0"), "{err}");
        assert!(paired_difference(&a, &a[..1], |s| s.success, &BootstrapConfig::default()).is_err());
        let nan = vec![item("1_0", f64::NAN), item("1_1", 0.0)];
        assert!(paired_difference(&a, &nan, |s| s.success, &BootstrapConfig::default()).is_err());
        let zero = BootstrapConfig { resamples: 0, ..BootstrapConfig::default() };
        assert!(paired_difference(&a, &a, |s| s.success, &zero).is_err());
    }
}

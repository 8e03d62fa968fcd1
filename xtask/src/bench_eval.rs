//! `cargo xtask bench eval`: wall time of loading + scoring R2R val_seen and val_unseen from `../shared`.
//!
//! Each run starts from the files on disk (annotations, submission, connectivity) and ends with the summary, as a
//! user's `sali-eval` call does. The submission follows the annotated paths (the "shortest" agent). With
//! `--write-submissions DIR` the same submissions are written out so that the official evaluator can be timed on
//! exactly the same input (`docs/benchmarks.md#sali-eval` says how the peers were run).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use sali_eval::{EvalConfig, EvalFiles, EvalInputs, Protocol, R2rEpisode, SubmissionFormat, Task};

/// Flags of `cargo xtask bench eval`.
#[derive(Debug, clap::Args)]
pub struct BenchEvalArgs {
    /// The shared data directory (default: $SALI_SHARED or ../shared).
    #[arg(long)]
    pub shared: Option<PathBuf>,
    /// Timed repetitions per split (the minimum and median are reported).
    #[arg(long, default_value_t = 20)]
    pub runs: usize,
    /// Also write the benchmark submissions here (`submit_<split>.json`).
    #[arg(long)]
    pub write_submissions: Option<PathBuf>,
}

pub fn run(args: &BenchEvalArgs) -> anyhow::Result<()> {
    let shared = args.shared.clone().unwrap_or_else(|| match std::env::var_os("SALI_SHARED") {
        Some(dir) => PathBuf::from(dir),
        None => crate::project_root().join("../shared"),
    });
    let conn = shared.join("data/matterport/connectivity");
    let tmp = std::env::temp_dir().join(format!("sali-bench-eval-{}", std::process::id()));
    let sub_dir = args.write_submissions.clone().unwrap_or_else(|| tmp.clone());
    std::fs::create_dir_all(&sub_dir).with_context(|| format!("creating {}", sub_dir.display()))?;
    println!("| split | scans | items | protocol | min ms | median ms |");
    println!("|---|---:|---:|---|---:|---:|");
    for split in ["val_seen", "val_unseen"] {
        let ann_path = shared.join(format!("data/r2r/R2R_{split}.json"));
        let sub_path = sub_dir.join(format!("submit_{split}.json"));
        write_shortest_submission(&ann_path, &sub_path)?;
        for protocol in [Protocol::Official, Protocol::Duet] {
            let mut times = Vec::with_capacity(args.runs);
            let mut last = None;
            for _ in 0..args.runs.max(1) {
                let t0 = Instant::now();
                let inputs = EvalInputs::load(&EvalFiles {
                    task: Task::R2r,
                    connectivity: conn.clone(),
                    annotations: vec![ann_path.clone()],
                    submission: sub_path.clone(),
                    format: SubmissionFormat::Auto,
                    bboxes: None,
                })?;
                let report = inputs.evaluate(&EvalConfig { protocol, allow_jumps: false })?;
                times.push(t0.elapsed().as_secs_f64() * 1e3);
                last = Some((inputs.annotations.scans().len(), report.summary.n));
            }
            times.sort_by(f64::total_cmp);
            let (scans, n) = last.unwrap_or_default();
            println!("| {split} | {scans} | {n} | {protocol:?} | {:.1} | {:.1} |", times[0], times[times.len() / 2]);
        }
    }
    if args.write_submissions.is_none() {
        std::fs::remove_dir_all(&tmp).ok();
    }
    Ok(())
}

/// A submission that follows each annotated path, for every instruction of the split.
fn write_shortest_submission(annotations: &Path, out: &Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(annotations).with_context(|| format!("reading {}", annotations.display()))?;
    let episodes: Vec<R2rEpisode> = serde_json::from_str(&text)?;
    let items: Vec<sali_eval::SubmissionItem> = episodes
        .iter()
        .flat_map(|ep| {
            (0..ep.instructions.len()).map(move |k| sali_eval::SubmissionItem {
                instr_id: format!("{}_{k}", ep.path_id),
                trajectory: ep.path.iter().map(|vp| (vp.clone(), 0.0, 0.0)).collect(),
                pred_obj_id: None,
            })
        })
        .collect();
    std::fs::write(out, serde_json::to_string(&items)?).with_context(|| format!("writing {}", out.display()))
}

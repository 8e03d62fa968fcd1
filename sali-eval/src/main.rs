//! `sali-eval`: score R2R / REVERIE submissions from the command line.
//!
//! Exit codes: 0 scored, 2 refused (bad input; one `error:` line on stderr), as clap does for bad flags.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use sali_eval::report::{JsonOutput, results_table, subset_summaries};
use sali_eval::{EvalConfig, EvalError, EvalFiles, EvalInputs, Protocol, SubmissionFormat, Task};

#[derive(Debug, Parser)]
#[command(name = "sali-eval", version, about = "Exact, fast R2R/REVERIE evaluation (official and DUET protocols)")]
struct Cli {
    #[command(subcommand)]
    task: TaskCmd,
}

#[derive(Debug, Subcommand)]
enum TaskCmd {
    /// Score an R2R submission (NE TL SR SPL OSR nDTW SDTW CLS).
    R2r(Common),
    /// Score a REVERIE submission (adds RGS RGSPL); needs --bboxes.
    Reverie {
        #[command(flatten)]
        common: Common,
        /// Merged object visibility file, `{"<scan>_<vp>": {objId: {name, visible_pos, bbox2d}}}`.
        #[arg(long)]
        bboxes: PathBuf,
    },
}

#[derive(Debug, Args)]
struct Common {
    /// Directory of `<scan>_connectivity.json` files.
    #[arg(long)]
    connectivity: PathBuf,
    /// Annotation file(s) of the split(s) to score (repeat the flag for several).
    #[arg(long, required = true)]
    annotations: Vec<PathBuf>,
    /// Submission: standard `[{"instr_id", "trajectory": [[vp, heading, elevation], ...]}]` or DUET segments.
    #[arg(long)]
    submission: PathBuf,
    /// Which evaluator to reproduce.
    #[arg(long, default_value = "official", value_parser = choices::<Protocol>(&Protocol::ALL.map(Protocol::name)))]
    protocol: Protocol,
    /// How to read trajectories.
    #[arg(long, default_value = "auto", value_parser = choices::<SubmissionFormat>(&SubmissionFormat::ALL.map(SubmissionFormat::name)))]
    format: SubmissionFormat,
    /// Official R2R protocol: charge the graph distance for steps between non-adjacent viewpoints instead of refusing.
    #[arg(long)]
    allow_jumps: bool,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Write per-instruction scores (JSON list) to this file.
    #[arg(long)]
    per_item: Option<PathBuf>,
    /// Add the SALI paper's instruction subsets S1 (rooms only), S2 (objects only), S3 (rich).
    #[arg(long)]
    subsets: bool,
    /// A baseline submission on the same instructions: also print the paired bootstrap 95 % interval of
    /// `--submission` minus it for SR, SPL (and RGS, RGSPL), resampling whole paths.
    #[arg(long)]
    paired_with: Option<PathBuf>,
    /// Bootstrap draws for `--paired-with`.
    #[arg(long, default_value_t = 2000)]
    resamples: usize,
    /// Seed of the bootstrap draws.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// A flag taking one of `names` (listed in `--help`), parsed with the type's `FromStr`: the library's types carry no
/// clap derives, so library users do not compile clap.
fn choices<T>(names: &[&'static str]) -> impl clap::builder::TypedValueParser<Value = T>
where
    T: std::str::FromStr<Err = String> + Clone + Send + Sync + 'static,
{
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(names.iter().copied()).try_map(|s| s.parse::<T>())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<(), EvalError> {
    let (common, bboxes) = match cli.task {
        TaskCmd::R2r(common) => (common, None),
        TaskCmd::Reverie { common, bboxes } => (common, Some(bboxes)),
    };
    let files = EvalFiles {
        task: if bboxes.is_some() { Task::Reverie } else { Task::R2r },
        connectivity: common.connectivity.clone(),
        annotations: common.annotations.clone(),
        submission: common.submission.clone(),
        format: common.format,
        bboxes,
    };
    let inputs = EvalInputs::load(&files)?;
    let config = EvalConfig { protocol: common.protocol, allow_jumps: common.allow_jumps };
    let report = inputs.evaluate(&config)?;
    let annotations = &inputs.annotations;

    const SHOWN: usize = 5;
    for w in report.warnings.iter().take(SHOWN) {
        eprintln!("warning: {w}");
    }
    if report.warnings.len() > SHOWN {
        eprintln!("warning: ... and {} more", report.warnings.len() - SHOWN);
    }
    if let Some(path) = &common.per_item {
        let text = serde_json::to_string_pretty(&report.items)
            .map_err(|e| EvalError::Format { path: path.clone(), message: e.to_string() })?;
        write_atomically(path, text.as_bytes())?;
    }
    let paired = match &common.paired_with {
        Some(baseline) => Some(paired_intervals(&files, baseline, &config, &report, &common)?),
        None => None,
    };
    let subsets = common.subsets.then(|| subset_summaries(&report, annotations));
    let mut stdout = std::io::stdout().lock();
    let out = if common.json {
        let json = JsonOutput {
            task: report.task,
            protocol: report.protocol,
            summary: &report.summary,
            warnings: report.warnings.len(),
            subsets,
        };
        let mut text = serde_json::to_string(&json).unwrap_or_default();
        text.push('\n');
        text
    } else {
        let label = format!("{:?} {:?}", report.task, report.protocol).to_lowercase();
        results_table(&report, &label, subsets.as_deref())
    };
    let out = match paired {
        Some(p) if !common.json => format!("{out}{p}"),
        _ => out,
    };
    stdout.write_all(out.as_bytes()).map_err(|e| EvalError::Io { path: "<stdout>".into(), source: e })
}

/// One per-instruction number of a report.
type ItemMetric = fn(&sali_eval::ItemScore) -> f64;

/// `--paired-with`: the baseline scored the same way, and one line per metric of `submission − baseline`.
fn paired_intervals(
    files: &EvalFiles,
    baseline: &Path,
    config: &EvalConfig,
    report: &sali_eval::Report,
    common: &Common,
) -> Result<String, EvalError> {
    use sali_eval::bootstrap::{BootstrapConfig, Unit, paired_difference};
    let base_files = EvalFiles { submission: baseline.to_path_buf(), ..files.clone() };
    let base = EvalInputs::load(&base_files)?.evaluate(config)?;
    let cfg = BootstrapConfig { resamples: common.resamples, confidence: 0.95, unit: Unit::Path, seed: common.seed };
    let mut metrics: Vec<(&str, ItemMetric)> = vec![("SR", |s| s.success), ("SPL", |s| s.spl)];
    if report.task == Task::Reverie {
        metrics.push(("RGS", |s| s.rgs.unwrap_or(0.0)));
        metrics.push(("RGSPL", |s| s.rgspl.unwrap_or(0.0)));
    }
    let mut out =
        format!("\npaired with {} ({} draws over paths, seed {}):\n", baseline.display(), cfg.resamples, cfg.seed);
    for (name, metric) in metrics {
        let i = paired_difference(&base.items, &report.items, metric, &cfg)?;
        out.push_str(&format!("  Δ{name} {:+.4}  95 % CI [{:+.4}, {:+.4}]\n", i.diff, i.lo, i.hi));
    }
    Ok(out)
}

/// The workspace's one atomic writer: an existing file is replaced whole or not at all.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), EvalError> {
    sali_io::write_atomically(path, |w| w.write_all(bytes))
        .map_err(|e| EvalError::Io { path: path.to_owned(), source: e })
}

//! `cargo xtask eval --connectivity DIR --annotations FILE --features FILE [--object-features FILE --bboxes FILE]
//! --checkpoint FILE [--config FILE]`: a DUET checkpoint on real scans with DUET's own feature files and
//! annotations, under DUET's test-time rules (M = 0), through `sali_agent::run_duet`. Writes DUET's
//! `submit_<split>.json` (REVERIE: `submit_<split>_dynamic.json`, DUET's name) and its metrics, scored by
//! sali-eval under DUET's protocol.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use sali_agent::{
    DuetRunConfig, Hdf5FeatureConfig, Hdf5Features, MatterSimScans, TaskKind, duet_env_order, duet_submission_json,
    load_duet_model, load_encoded_episodes, run_duet,
};
use sali_eval::report::{JsonOutput, results_table};
use sali_eval::{Annotations, Connectivity, EvalConfig, Evaluator, ObjectVisibility, Protocol, Submission};

/// The flags of a real-data run (flattened into `cargo xtask eval`'s).
#[derive(Debug, clap::Args)]
pub struct RealArgs {
    /// Matterport connectivity folder (`<scan>_connectivity.json`): run a DUET checkpoint on real scans.
    #[arg(long, requires_all = ["annotations", "features", "checkpoint"])]
    pub connectivity: Option<PathBuf>,
    /// DUET annotation file with `instr_encodings` (`R2R_<split>_enc.json`, `REVERIE_<split>_enc.json`); the
    /// split is read from its name.
    #[arg(long, requires = "connectivity")]
    pub annotations: Option<PathBuf>,
    /// REVERIE's HDF5 object features (`obj.avg.top3.min80_vit_base_patch16_224_imagenet.hdf5`).
    #[arg(long, requires_all = ["connectivity", "bboxes"])]
    pub object_features: Option<PathBuf>,
    /// REVERIE's `BBoxes.json` (the evaluator's object visibility).
    #[arg(long, requires = "object_features")]
    pub bboxes: Option<PathBuf>,
    /// DUET checkpoint (`.pt` as DUET saves it) or safetensors (DUET's keys, e.g. from `cargo xtask convert-duet`).
    #[arg(long, requires = "connectivity")]
    pub checkpoint: Option<PathBuf>,
    /// The model's config.json (DUET/BERT field names); optional for a safetensors file written by convert-duet.
    #[arg(long, requires = "connectivity")]
    pub config: Option<PathBuf>,
    /// Episodes stepped together (DUET's `--batch_size`; results do not depend on it).
    #[arg(long, default_value_t = 8, requires = "connectivity")]
    pub batch_size: usize,
}

/// The split named by a DUET annotation file: `R2R_val_unseen_enc.json` → `val_unseen`.
fn split_of(annotations: &Path) -> String {
    let stem = annotations.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stem = stem.strip_suffix(".json").unwrap_or(&stem);
    let stem = stem.strip_suffix("_enc").unwrap_or(stem);
    let stem = stem.split_once('_').map_or(stem, |(_, rest)| rest);
    if stem.is_empty() { "split".into() } else { stem.into() }
}

/// Runs and scores; `features` is `cargo xtask eval --features` (DUET's HDF5 view features), `out` its `--out`.
pub fn run(args: &RealArgs, features: Option<&Path>, root: &Path, out: &Path, json: bool) -> anyhow::Result<()> {
    let path = |p: &Option<PathBuf>, flag: &str| -> anyhow::Result<PathBuf> {
        match p {
            Some(p) => Ok(root.join(p)),
            None => bail!("--connectivity needs {flag}"),
        }
    };
    let connectivity = path(&args.connectivity, "")?;
    let annotations = path(&args.annotations, "--annotations")?;
    let checkpoint = path(&args.checkpoint, "--checkpoint")?;
    let config = args.config.as_ref().map(|c| root.join(c));
    let model = load_duet_model(&checkpoint, config.as_deref())
        .with_context(|| format!("loading the model {}", checkpoint.display()))?;
    let cfg = model.config().clone();
    let task = if cfg.has_objects() { TaskKind::Reverie } else { TaskKind::R2r };
    if task == TaskKind::Reverie && args.object_features.is_none() {
        bail!(
            "the model has an object head (obj_feat_size {}): REVERIE needs --object-features and --bboxes",
            cfg.obj_feat_size
        );
    }
    if task == TaskKind::R2r && args.object_features.is_some() {
        bail!("--object-features given, but the model has no object head (obj_feat_size 0)");
    }
    let features = Hdf5Features::open(Hdf5FeatureConfig {
        views: path(&features.map(Path::to_path_buf), "--features (DUET's HDF5 view features)")?,
        objects: args.object_features.as_ref().map(|p| root.join(p)),
        image_feat_size: cfg.image_feat_size,
        obj_feat_size: cfg.obj_feat_size,
        max_objects: None,
    })?;
    let mut episodes = load_encoded_episodes(&annotations, task)?;
    // DUET's env order (`random.seed(0); random.shuffle`): the submission comes out byte for byte as DUET's.
    duet_env_order(&mut episodes, 0);
    let mut scans: Vec<String> = episodes.iter().map(|e| e.episode.scan.clone()).collect();
    scans.sort();
    scans.dedup();
    let sim = MatterSimScans::load(&connectivity, &scans)?;

    let started = Instant::now();
    let config = DuetRunConfig { batch_size: args.batch_size, ..DuetRunConfig::default() };
    let run = run_duet(&model, &features, &sim, &episodes, config, &mut |_| {})?;
    let seconds = started.elapsed().as_secs_f64();

    let split = split_of(&annotations);
    let stem = match task {
        TaskKind::R2r => format!("submit_{split}"),
        TaskKind::Reverie => format!("submit_{split}_dynamic"),
    };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let sub_path = out.join(format!("{stem}.json"));
    crate::output::write(&sub_path, duet_submission_json(&run.results, task)?.as_bytes())?;

    // Score the file as written, under DUET's protocol (its trajectories are legs of map paths).
    let graphs = Connectivity::load(&connectivity, &scans)?;
    let (ann, vis) = match task {
        TaskKind::R2r => (Annotations::load_r2r(&[&annotations])?, None),
        TaskKind::Reverie => {
            let bboxes = path(&args.bboxes, "--bboxes")?;
            (Annotations::load_reverie(&[&annotations])?, Some(ObjectVisibility::load(&bboxes)?))
        }
    };
    let sub = Submission::load(&sub_path, sali_eval::SubmissionFormat::Auto)?;
    let eval = EvalConfig { protocol: Protocol::Duet, allow_jumps: false };
    let report = Evaluator::new(&graphs, &ann, vis.as_ref()).evaluate(&sub, &eval)?;
    let summary = JsonOutput {
        task: report.task,
        protocol: Protocol::Duet,
        summary: &report.summary,
        warnings: report.warnings.len(),
        subsets: None,
    };
    let text = serde_json::to_string_pretty(&summary)?;
    crate::output::write(&out.join(format!("metrics_{stem}.json")), text.as_bytes())?;
    if json {
        println!("{text}");
    } else {
        let label = format!("{} {split} (DUET checkpoint, real scans)", task.name());
        println!("{}", results_table(&report, &label, None));
        println!(
            "{} episodes in {seconds:.2} s ({:.1} episodes/s); wrote {} and its metrics to {}",
            run.results.len(),
            run.results.len() as f64 / seconds.max(1e-9),
            sub_path.display(),
            out.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::split_of;

    #[test]
    fn the_split_comes_from_duet_file_names() {
        assert_eq!(split_of("a/R2R_val_unseen_enc.json".as_ref()), "val_unseen");
        assert_eq!(split_of("REVERIE_test.json".as_ref()), "test");
    }
}

//! `cargo xtask eval --world DIR --split SPLIT --task r2r|reverie --memory reality`: run the agent over a world's
//! split, write the submission, and score it with sali-eval (official protocol).

use std::path::Path;
use std::sync::Arc;

use anyhow::{Context, bail};
use candle_core::Device;
use sali_agent::{
    Agent, AgentConfig, FeatureSource, FileFeatures, HistogramConfig, SemanticHistogramFeatures, TaskKind,
    load_episodes,
};
use sali_env::{ObservationSource, PanoramaConfig, RenderSource, ViewConfig, WorldData};
use sali_eval::report::{JsonOutput, results_table, subset_summaries};
use sali_eval::{
    Annotations, BBoxesFile, Connectivity, EvalConfig, Evaluator, ObjectVisibility, Protocol, Submission,
    SubmissionFormat,
};
use sali_policy::BertTokenizer;
use sali_policy::{Config, GlocalTextPathNavCMT};

/// Which memory the agent keeps (the paper's Table 2 rows); only reality runs until imagination lands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Memory {
    /// Real nodes only (M = 0).
    Reality,
}

/// What the run is compared against (`--control`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Control {
    /// The agent on the episodes as annotated.
    None,
    /// The agent on the episodes with the instructions of other paths (seeded by `--seed`): does it read them?
    ShuffledInstructions,
    /// No model: 5 moves to random unvisited neighbours (seeded by `--seed`).
    RandomWalk,
}

/// What an agent run needs, from the flags.
#[derive(Debug)]
pub struct AgentRun<'a> {
    pub world: &'a Path,
    pub split: &'a str,
    pub task: TaskKind,
    pub memory: Memory,
    pub weights: &'a Path,
    /// A feature file of the world (`cargo xtask features`); `None`: the semantic-histogram baseline.
    pub features: Option<&'a Path>,
    pub out: &'a Path,
    pub json: bool,
    pub control: Control,
    pub seed: u64,
}

pub fn run(a: &AgentRun<'_>) -> anyhow::Result<()> {
    let Memory::Reality = a.memory;
    let mut episodes = load_episodes(a.world, a.task, a.split)?;
    if a.control == Control::ShuffledInstructions {
        episodes = sali_agent::shuffle_instructions(&episodes, a.seed)?;
    }
    let connectivity = Connectivity::load_all(&a.world.join("connectivity"))?;
    let (results, label) = if a.control == Control::RandomWalk {
        let config = sali_agent::RandomWalkConfig { seed: a.seed, ..Default::default() };
        (sali_agent::random_walk(&episodes, &connectivity, config)?, format!("random walk ({} moves)", config.hops))
    } else {
        run_agent(a, &episodes, &connectivity)?
    };
    let label = format!("{} {} {label}", a.task.name(), a.split);
    score(a, &results, &connectivity, &label)
}

/// The policy over `episodes`; the results and a label for the table.
fn run_agent(
    a: &AgentRun<'_>,
    episodes: &[sali_agent::Episode],
    connectivity: &Connectivity,
) -> anyhow::Result<(Vec<sali_agent::EpisodeResult>, String)> {
    let cfg_path = a.weights.join("config.json");
    let weights_path = a.weights.join("weights.safetensors");
    if !cfg_path.is_file() || !weights_path.is_file() {
        bail!(
            "no policy weights in {} (need config.json and weights.safetensors; pass --weights DIR)",
            a.weights.display()
        );
    }
    let cfg = Config::from_file(&cfg_path).with_context(|| format!("reading {}", cfg_path.display()))?;
    if (a.task == TaskKind::Reverie) != cfg.has_objects() {
        bail!(
            "{}: a {} model (obj_feat_size {}) cannot run task {}",
            cfg_path.display(),
            if cfg.has_objects() { "REVERIE" } else { "R2R" },
            cfg.obj_feat_size,
            a.task.name()
        );
    }
    let model = GlocalTextPathNavCMT::from_safetensors(&weights_path, &cfg, &Device::Cpu)
        .with_context(|| format!("the weights {} do not fit {}", weights_path.display(), cfg_path.display()))?;
    let vocab = [a.weights.join("vocab.txt"), crate::project_root().join("fixtures/vocab.txt")]
        .into_iter()
        .find(|p| p.is_file())
        .context("no vocab.txt beside the weights nor in fixtures/")?;
    let tokenizer =
        BertTokenizer::from_vocab_file(&vocab, 200).with_context(|| format!("reading {}", vocab.display()))?;

    let data = Arc::new(WorldData::from_dir(a.world).with_context(|| format!("reading {}", a.world.display()))?);
    let bboxes_path = a.world.join("reverie/BBoxes.json");
    let bboxes: Option<BBoxesFile> = match a.task {
        TaskKind::R2r => None,
        TaskKind::Reverie => Some(
            serde_json::from_slice(
                &std::fs::read(&bboxes_path).with_context(|| format!("reading {}", bboxes_path.display()))?,
            )
            .with_context(|| format!("parsing {}", bboxes_path.display()))?,
        ),
    };
    let (features, features_label): (Box<dyn FeatureSource>, &str) = match a.features {
        Some(path) => {
            let file = sali_policy::FeatureFile::open(path)
                .with_context(|| format!("opening the feature file {}", path.display()))?;
            file.ensure_feature_size(cfg.image_feat_size)
                .with_context(|| format!("{} does not fit {}", path.display(), cfg_path.display()))?;
            (Box::new(FileFeatures::new(file, HistogramConfig::default().max_objects)), "view-encoder features")
        }
        None => {
            let config = HistogramConfig { dim: cfg.image_feat_size, ..HistogramConfig::default() };
            (Box::new(SemanticHistogramFeatures::new(data.clone(), bboxes, config)?), "histogram features")
        }
    };
    let scans: Vec<String> = data.scans().map(str::to_owned).collect();
    let source: Arc<dyn ObservationSource> =
        Arc::new(RenderSource::from_world_dir(a.world, &scans, PanoramaConfig { height: 64 }, ViewConfig::default())?);
    let agent = Agent {
        model: (&model).into(),
        tokenizer: &tokenizer,
        features: features.as_ref(),
        connectivity,
        source: Some(source),
        imagination: None,
        config: AgentConfig::default(),
    };

    let bar = indicatif::ProgressBar::new(episodes.len() as u64).with_style(
        indicatif::ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} episodes, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(format!("{} {}", a.task.name(), a.split));
    let results = agent.run(episodes, &mut |done| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    let control = if a.control == Control::ShuffledInstructions { ", shuffled instructions" } else { "" };
    Ok((results, format!("reality ({features_label}{control})")))
}

/// Write the submission and its records, score the file as written, print and write the metrics.
fn score(
    a: &AgentRun<'_>,
    results: &[sali_agent::EpisodeResult],
    connectivity: &Connectivity,
    label: &str,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let stem = match a.task {
        TaskKind::R2r => format!("submit_{}", a.split),
        TaskKind::Reverie => format!("submit_{}_reverie", a.split),
    };
    let sub_path = a.out.join(format!("{stem}.json"));
    let submission = sali_agent::submission_json(results, connectivity, a.task)?;
    write(&sub_path, &serde_json::to_string(&submission)?)?;
    write(&a.out.join(format!("{stem}_records.json")), &serde_json::to_string(results)?)?;

    // Score the file as written, as `sali-eval` on its own would.
    let ann_path = sali_agent::scoring_annotation_path(a.world, a.task, a.split);
    let (ann, vis) = match a.task {
        TaskKind::R2r => (Annotations::load_r2r(&[&ann_path])?, None),
        TaskKind::Reverie => (
            Annotations::load_reverie(&[&ann_path])?,
            Some(ObjectVisibility::load(&a.world.join("reverie/BBoxes.json"))?),
        ),
    };
    let sub = Submission::load(&sub_path, SubmissionFormat::Auto)?;
    let config = EvalConfig { protocol: Protocol::Official, allow_jumps: false };
    let report = Evaluator::new(connectivity, &ann, vis.as_ref()).evaluate(&sub, &config)?;
    let subsets = subset_summaries(&report, &ann);
    let json = JsonOutput {
        task: report.task,
        protocol: Protocol::Official,
        summary: &report.summary,
        warnings: report.warnings.len(),
        subsets: Some(subsets.clone()),
    };
    let json_text = serde_json::to_string_pretty(&json)?;
    write(&a.out.join(format!("metrics_{stem}.json")), &json_text)?;
    if a.json {
        println!("{json_text}");
    } else {
        println!("{}", results_table(&report, label, Some(&subsets)));
        println!("wrote {} and its metrics to {}", sub_path.display(), a.out.display());
    }
    Ok(())
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    crate::output::write(path, text.as_bytes())
}

//! `cargo xtask eval --world DIR --split SPLIT --task r2r|reverie --memory reality|imagination|hybrid`: run the agent
//! over a world's split, write the submission, and score it with sali-eval (official protocol).

use std::io::IsTerminal;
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
use sali_policy::{Config, Gamma, GlocalTextPathNavCMT, SaliConfig, SaliPolicy};

use crate::imagination::{ImaginationFlags, ImaginationKit, ImaginationSettings, Memory, load_kit};

/// What the run is compared against (`--control`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Control {
    /// The agent on the episodes as annotated.
    None,
    /// The agent on the episodes with the instructions of other paths (seeded by `--seed`): does it read them?
    ShuffledInstructions,
    /// No model: 5 moves to random unvisited neighbours (seeded by `--seed`).
    RandomWalk,
    /// REVERIE: the agent's own trajectories, each naming a random object visible where it stopped (seeded by
    /// `--seed`): the RGS that stopping right earns without grounding the object.
    RandomObject,
}

/// What an agent run needs, from the flags.
#[derive(Debug)]
pub struct AgentRun<'a> {
    pub world: &'a Path,
    pub split: &'a str,
    pub task: TaskKind,
    pub memory: Memory,
    /// Imagination settings (checked against the memory).
    pub imagination: ImaginationSettings,
    /// Where the imagination models and the view encoder are.
    pub imagination_flags: &'a ImaginationFlags,
    pub weights: &'a Path,
    /// A feature file of the world (`cargo xtask features`); `None`: the semantic-histogram baseline.
    pub features: Option<&'a Path>,
    /// Run only the first this many episodes.
    pub max_episodes: Option<usize>,
    pub out: &'a Path,
    pub json: bool,
    pub control: Control,
    pub seed: u64,
}

pub fn run(a: &AgentRun<'_>) -> anyhow::Result<()> {
    if a.control == Control::RandomObject && a.task != TaskKind::Reverie {
        bail!("--control random-object is REVERIE's (an R2R episode names no object)");
    }
    let mut episodes = load_episodes(a.world, a.task, a.split)?;
    if let Some(n) = a.max_episodes {
        episodes.truncate(n);
    }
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

/// Runs of at most this many episodes keep every step's memory snapshot (for the memory map).
const PICTURE_RUN_EPISODES: usize = 100;

/// What every run on one world shares: graphs, features, tokenizer, panoramas and the policy's config.
pub struct EvalContext {
    pub data: Arc<WorldData>,
    pub tokenizer: BertTokenizer,
    pub features: Box<dyn FeatureSource>,
    pub features_label: &'static str,
    pub source: Arc<dyn ObservationSource>,
    pub cfg: Config,
}

impl EvalContext {
    /// Open `world` for `task` with the config beside `weights` and the features of `features` (`None`: the
    /// semantic-histogram baseline).
    pub fn open(world: &Path, task: TaskKind, weights: &Path, features: Option<&Path>) -> anyhow::Result<Self> {
        let cfg_path = weights.join("config.json");
        if !cfg_path.is_file() || !weights.join("weights.safetensors").is_file() {
            bail!(
                "no policy weights in {} (need config.json and weights.safetensors; pass --weights DIR)",
                weights.display()
            );
        }
        let cfg = Config::from_file(&cfg_path).with_context(|| format!("reading {}", cfg_path.display()))?;
        if (task == TaskKind::Reverie) != cfg.has_objects() {
            bail!(
                "{}: a {} model (obj_feat_size {}) cannot run task {}",
                cfg_path.display(),
                if cfg.has_objects() { "REVERIE" } else { "R2R" },
                cfg.obj_feat_size,
                task.name()
            );
        }
        let vocab = [weights.join("vocab.txt"), crate::project_root().join("fixtures/vocab.txt")]
            .into_iter()
            .find(|p| p.is_file())
            .context("no vocab.txt beside the weights nor in fixtures/")?;
        let tokenizer =
            BertTokenizer::from_vocab_file(&vocab, 200).with_context(|| format!("reading {}", vocab.display()))?;
        let data = Arc::new(WorldData::from_dir(world).with_context(|| format!("reading {}", world.display()))?);
        let bboxes_path = world.join("reverie/BBoxes.json");
        let bboxes: Option<BBoxesFile> = match task {
            TaskKind::R2r => None,
            TaskKind::Reverie => Some(
                serde_json::from_slice(
                    &std::fs::read(&bboxes_path).with_context(|| format!("reading {}", bboxes_path.display()))?,
                )
                .with_context(|| format!("parsing {}", bboxes_path.display()))?,
            ),
        };
        let (features, features_label): (Box<dyn FeatureSource>, &'static str) = match features {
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
        // Panoramas at the imagination models' height (64 rows), only rendered when imagination asks.
        let source: Arc<dyn ObservationSource> = Arc::new(RenderSource::from_world_dir(
            world,
            &scans,
            PanoramaConfig { height: 64 },
            ViewConfig::default(),
        )?);
        Ok(Self { data, tokenizer, features, features_label, source, cfg })
    }
}

/// One run's imagination: the loaded kit, the tree of its setting, and the cache it shares with other runs.
#[derive(Clone, Copy)]
pub struct RunImagination<'a> {
    pub kit: &'a ImaginationKit,
    pub tree: &'a sali_imagine::ImaginationTree,
    pub cache: &'a sali_agent::ImaginationCache,
}

/// One run of [`run_episodes`]: the policy, its memory settings and imagination, a label for the progress bar, and
/// whether the memory is snapshot at every step (for pictures).
#[derive(Clone, Copy)]
pub struct RunSpec<'a> {
    pub policy: &'a LoadedPolicy,
    pub settings: &'a ImaginationSettings,
    pub imagination: Option<RunImagination<'a>>,
    pub label: &'a str,
    pub snapshots: Option<sali_graph::ExportConfig>,
}

/// Run a spec's policy over `episodes` with its memory; the results and the seconds taken.
pub fn run_episodes(
    ctx: &EvalContext,
    connectivity: &Connectivity,
    spec: &RunSpec<'_>,
    episodes: &[sali_agent::Episode],
) -> anyhow::Result<(Vec<sali_agent::EpisodeResult>, f64)> {
    let RunSpec { policy, settings, imagination, label, snapshots } = *spec;
    if settings.memory != sali_agent::MemoryMode::Reality && imagination.is_none() {
        bail!("memory `{}` without the imagination models", settings.memory.name());
    }
    let memory = sali_graph::MemoryConfig {
        pruning: sali_graph::PruningConfig {
            max_imagined: settings.max_imagined,
            ..sali_graph::PruningConfig::default()
        },
    };
    let agent = Agent {
        model: policy.policy(),
        tokenizer: &ctx.tokenizer,
        features: ctx.features.as_ref(),
        connectivity,
        source: Some(ctx.source.clone()),
        imagination: imagination.map(|i| i.kit.parts(i.tree, Some(i.cache))),
        config: AgentConfig { memory_mode: settings.memory, memory, snapshots, ..AgentConfig::default() },
    };
    let bar = if std::io::stderr().is_terminal() {
        indicatif::ProgressBar::new(episodes.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} episodes, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(label.to_owned());
    let start = std::time::Instant::now();
    let results = agent.run(episodes, &mut |done| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    Ok((results, start.elapsed().as_secs_f64()))
}

/// The policy over `episodes`; the results and a label for the table.
fn run_agent(
    a: &AgentRun<'_>,
    episodes: &[sali_agent::Episode],
    connectivity: &Connectivity,
) -> anyhow::Result<(Vec<sali_agent::EpisodeResult>, String)> {
    let ctx = EvalContext::open(a.world, a.task, a.weights, a.features)?;
    let policy = LoadedPolicy::load(&a.weights.join("weights.safetensors"), &ctx.cfg, a.memory, a.imagination.gamma)?;
    let kit = match a.memory {
        Memory::Reality => None,
        _ => Some(load_kit(&crate::project_root(), a.imagination_flags, &a.imagination, &ctx.data, a.seed)?),
    };
    let cache = sali_agent::ImaginationCache::new();
    let imagination = kit.as_ref().map(|k| RunImagination { kit: k, tree: &k.tree, cache: &cache });
    let label = format!("{} {}", a.task.name(), a.split);
    // Memory snapshots feed the pictures; only a short run keeps them all.
    let snapshots = (episodes.len() <= PICTURE_RUN_EPISODES).then_some(sali_graph::ExportConfig::default());
    let spec = RunSpec { policy: &policy, settings: &a.imagination, imagination, label: &label, snapshots };
    let (mut results, seconds) = run_episodes(&ctx, connectivity, &spec, episodes)?;
    if a.control == Control::RandomObject {
        sali_agent::random_objects(&mut results, ctx.features.as_ref(), a.seed)?;
    }
    if !a.json {
        let pictures = crate::eval_pictures::write(&crate::eval_pictures::PictureInputs {
            out: a.out,
            world: a.world,
            data: &ctx.data,
            results: &results,
            source: ctx.source.as_ref(),
            imagination: kit.as_ref().map(|k| (k, &k.tree)),
        })?;
        if !pictures.is_empty() {
            eprintln!("pictures: {}", pictures.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
        }
    }
    let stats = cache.stats();
    if a.memory != Memory::Reality {
        eprintln!(
            "imagination: {} trees ({} panoramas) imagined, {} from the cache; tree {:.1} s, encoding {:.1} s",
            stats.trees, stats.panoramas, stats.cache_hits, stats.tree_seconds, stats.encode_seconds,
        );
    }
    eprintln!(
        "{:.2} s per episode ({} episodes, {:.1} s)",
        seconds / episodes.len().max(1) as f64,
        episodes.len(),
        seconds
    );
    let control = match a.control {
        Control::ShuffledInstructions => ", shuffled instructions",
        Control::RandomObject => ", random visible object",
        Control::None | Control::RandomWalk => "",
    };
    Ok((results, format!("{} ({}{control})", a.imagination.label(), ctx.features_label)))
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
    let (mut ann, vis) = scoring_inputs(a.world, a.task, a.split)?;
    // A run of the split's first N episodes is scored on those.
    let ran: std::collections::HashSet<&str> = results.iter().map(|r| r.instr_id.as_str()).collect();
    ann.retain_ids(|id| ran.contains(id));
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

/// A policy checkpoint as the run needs it: DUET for reality, SALI for an imagination or hybrid memory (a SALI
/// checkpoint also runs reality: without imagination inputs it is DUET exactly).
pub enum LoadedPolicy {
    Duet(Box<GlocalTextPathNavCMT>),
    Sali(Box<SaliPolicy>),
}

impl LoadedPolicy {
    pub fn load(path: &Path, cfg: &Config, memory: Memory, gamma: Gamma) -> anyhow::Result<Self> {
        let sali = || {
            SaliPolicy::from_safetensors(path, cfg, SaliConfig { gamma }, &Device::Cpu).with_context(|| {
                format!(
                    "{} is not a SALI checkpoint for this config (train one with `cargo xtask train sali`, or run \
                     `--memory reality`)",
                    path.display()
                )
            })
        };
        if memory != Memory::Reality {
            return Ok(Self::Sali(Box::new(sali()?)));
        }
        match GlocalTextPathNavCMT::from_safetensors(path, cfg, &Device::Cpu) {
            Ok(m) => Ok(Self::Duet(Box::new(m))),
            Err(sali_policy::PolicyError::UnusedWeights { first, .. }) if first.starts_with("imagination_") => {
                Ok(Self::Sali(Box::new(sali()?)))
            }
            Err(e) => {
                Err(anyhow::Error::new(e).context(format!("the weights {} do not fit the config", path.display())))
            }
        }
    }

    pub fn policy(&self) -> sali_agent::Policy<'_> {
        match self {
            Self::Duet(m) => m.as_ref().into(),
            Self::Sali(s) => s.as_ref().into(),
        }
    }
}

/// What a split is scored against: its annotations (the test split's goal copy) and, for REVERIE, the visibility.
pub(crate) fn scoring_inputs(
    world: &Path,
    task: TaskKind,
    split: &str,
) -> anyhow::Result<(Annotations, Option<ObjectVisibility>)> {
    let ann_path = sali_agent::scoring_annotation_path(world, task, split);
    Ok(match task {
        TaskKind::R2r => (Annotations::load_r2r(&[&ann_path])?, None),
        TaskKind::Reverie => (
            Annotations::load_reverie(&[&ann_path])?,
            Some(ObjectVisibility::load(&world.join("reverie/BBoxes.json"))?),
        ),
    })
}

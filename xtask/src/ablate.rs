//! `cargo xtask ablate --world DIR --split SPLIT [--task r2r|reverie] --out DIR [--json]`: every row of the paper's
//! Tables 2–5 on the same episodes, each row's submission, metrics and inference time, and the paired bootstrap 95 %
//! interval of each row's SR and SPL difference against `reality`.
//!
//! Rows that imagine with the same tree (same M, cap and models) share one imagination cache: a tree for a history
//! is imagined once however many rows walk past it, which changes the work, never a result.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, bail};
use sali_agent::{ImaginationCache, TaskKind, load_episodes};
use sali_eval::bootstrap::{BootstrapConfig, Unit, paired_difference};
use sali_eval::report::JsonOutput;
use sali_eval::{Connectivity, EvalConfig, Evaluator, Protocol, Report, Submission};
use serde::Serialize;

use crate::eval_agent::{EvalContext, LoadedPolicy, RunImagination, RunSpec, run_episodes, scoring_inputs};
use crate::imagination::{ImaginationFlags, ImaginationSettings, Memory, build_tree, load_kit};

/// Flags of `cargo xtask ablate`.
#[derive(Debug, clap::Args)]
pub struct AblateArgs {
    /// World folder (written by `gen-world`).
    #[arg(long)]
    pub world: PathBuf,
    /// Split to run every row on.
    #[arg(long, default_value = "val_unseen")]
    pub split: String,
    /// Task.
    #[arg(long, value_enum, default_value_t = crate::eval::Task::R2r)]
    pub task: crate::eval::Task,
    /// Output folder: `<row>/submit_<split>.json`, `ablation.md`, `ablation.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Print `ablation.json` instead of the table.
    #[arg(long)]
    pub json: bool,
    /// The world's view features (`cargo xtask features`; default: the world's `features.safetensors`, else computed
    /// into the output folder).
    #[arg(long)]
    pub features: Option<PathBuf>,
    /// The reality-only policy (row `reality`).
    #[arg(long)]
    pub reality_weights: Option<PathBuf>,
    /// The SALI policy (every other row).
    #[arg(long)]
    pub sali_weights: Option<PathBuf>,
    /// Run only these rows (comma-separated); `reality` always runs, as every interval is against it.
    #[arg(long, value_delimiter = ',')]
    pub rows: Vec<String>,
    /// Run only the first N episodes of the split.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Bootstrap draws.
    #[arg(long, default_value_t = 2000)]
    pub resamples: usize,
    /// Seed of imagination's noise and of the bootstrap.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The imagination models (`cargo xtask train imagine`).
    #[arg(long, default_value = "fixtures/weights/imagine")]
    pub imagine_weights: PathBuf,
    /// The view encoder (`cargo xtask train view-encoder`).
    #[arg(long, default_value = "fixtures/weights/view-encoder")]
    pub view_encoder: PathBuf,
}

/// One row of the tables: its name, the `cargo xtask eval` flags that give it, and the settings.
struct Row {
    name: &'static str,
    flags: &'static str,
    memory: Memory,
    imagination: ImaginationFlags,
    /// The reality row runs the reality-only checkpoint; every other row the SALI one.
    weights: Checkpoint,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Checkpoint {
    Reality,
    Sali,
}

fn rows(base: &ImaginationFlags) -> Vec<Row> {
    let with = |f: fn(&mut ImaginationFlags)| {
        let mut g = base.clone();
        f(&mut g);
        g
    };
    vec![
        Row {
            name: "reality",
            flags: "--memory reality",
            memory: Memory::Reality,
            imagination: base.clone(),
            weights: Checkpoint::Reality,
        },
        // A control beyond the paper's tables: the SALI checkpoint with imagination off separates what SALI's
        // fine-tuning changed from what imagination adds.
        Row {
            name: "reality_sali_weights",
            flags: "--memory reality --weights <sali>",
            memory: Memory::Reality,
            imagination: base.clone(),
            weights: Checkpoint::Sali,
        },
        Row {
            name: "imagination",
            flags: "--memory imagination",
            memory: Memory::Imagination,
            imagination: base.clone(),
            weights: Checkpoint::Sali,
        },
        Row {
            name: "hybrid",
            flags: "--memory hybrid",
            memory: Memory::Hybrid,
            imagination: base.clone(),
            weights: Checkpoint::Sali,
        },
        Row {
            name: "m1_n4",
            flags: "--steps 1 --max-imagined 4",
            memory: Memory::Hybrid,
            imagination: with(|g| g.steps = Some(1)),
            weights: Checkpoint::Sali,
        },
        Row {
            name: "m2_n4",
            flags: "--steps 2 --max-imagined 4",
            memory: Memory::Hybrid,
            imagination: base.clone(),
            weights: Checkpoint::Sali,
        },
        Row {
            name: "m2_n8",
            flags: "--steps 2 --max-imagined 8",
            memory: Memory::Hybrid,
            imagination: with(|g| g.max_imagined = Some(8)),
            weights: Checkpoint::Sali,
        },
        Row {
            name: "aux_none",
            flags: "--no-room-model --no-waypoint-model",
            memory: Memory::Hybrid,
            imagination: with(|g| {
                g.no_room_model = true;
                g.no_waypoint_model = true;
            }),
            weights: Checkpoint::Sali,
        },
        Row {
            name: "aux_room",
            flags: "--no-waypoint-model",
            memory: Memory::Hybrid,
            imagination: with(|g| g.no_waypoint_model = true),
            weights: Checkpoint::Sali,
        },
        Row {
            name: "aux_waypoint",
            flags: "--no-room-model",
            memory: Memory::Hybrid,
            imagination: with(|g| g.no_room_model = true),
            weights: Checkpoint::Sali,
        },
        Row {
            name: "gamma_fixed",
            flags: "--gamma 0.5",
            memory: Memory::Hybrid,
            imagination: with(|g| g.gamma = Some(sali_policy::Gamma::Fixed(0.5))),
            weights: Checkpoint::Sali,
        },
    ]
}

/// What `ablation.json` holds per row.
#[derive(Debug, Serialize)]
struct RowOut<'a> {
    name: &'a str,
    flags: &'a str,
    metrics: serde_json::Value,
    seconds_per_episode: f64,
    ci_vs_reality: CiOut,
    /// Imagination's work for this row: trees imagined new (others came from the shared cache).
    imagined_trees: usize,
}

#[derive(Debug, Serialize)]
struct CiOut {
    sr: [f64; 2],
    spl: [f64; 2],
    sr_diff: f64,
    spl_diff: f64,
}

pub fn run(args: &AblateArgs) -> anyhow::Result<()> {
    let root = crate::project_root();
    let task = match args.task {
        crate::eval::Task::R2r => TaskKind::R2r,
        crate::eval::Task::Reverie => TaskKind::Reverie,
    };
    let base = ImaginationFlags {
        imagine_weights: args.imagine_weights.clone(),
        view_encoder: args.view_encoder.clone(),
        ..ImaginationFlags::default()
    };
    let all = rows(&base);
    for r in &args.rows {
        if !all.iter().any(|row| row.name == r) {
            bail!("unknown row `{r}` (rows: {})", all.iter().map(|r| r.name).collect::<Vec<_>>().join(", "));
        }
    }
    let selected: Vec<&Row> = all
        .iter()
        .filter(|r| r.name == "reality" || args.rows.is_empty() || args.rows.iter().any(|n| n == r.name))
        .collect();
    let world = root.join(&args.world);
    let out = root.join(&args.out);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let reality_weights = args
        .reality_weights
        .as_ref()
        .map(|p| root.join(p))
        .unwrap_or_else(|| crate::eval::default_weights(&root, Memory::Reality, task));
    let sali_weights = args
        .sali_weights
        .as_ref()
        .map(|p| root.join(p))
        .unwrap_or_else(|| crate::eval::default_weights(&root, Memory::Hybrid, task));
    let features = match &args.features {
        Some(f) => root.join(f),
        None => crate::eval::world_features(&world, &root.join(&args.view_encoder), &out)?,
    };

    let ctx = EvalContext::open(&world, task, &reality_weights, Some(&features))?;
    let sali_cfg = sali_policy::Config::from_file(&sali_weights.join("config.json"))
        .with_context(|| format!("reading {}", sali_weights.join("config.json").display()))?;
    if sali_cfg != ctx.cfg {
        bail!("{} and {} are models of different sizes", reality_weights.display(), sali_weights.display());
    }
    let connectivity = Connectivity::load_all(&world.join("connectivity"))?;
    let mut episodes = load_episodes(&world, task, &args.split)?;
    if let Some(n) = args.episodes {
        episodes.truncate(n);
    }
    let (mut annotations, visibility) = scoring_inputs(&world, task, &args.split)?;
    let ran: std::collections::HashSet<String> = episodes.iter().map(|e| e.instr_id.clone()).collect();
    annotations.retain_ids(|id| ran.contains(id));
    let default_settings = base.settings(Memory::Hybrid)?;
    let kit = load_kit(&root, &base, &default_settings, &ctx.data, args.seed)?;
    // One cache per distinct tree (M, cap, models); the label of the settings without γ and memory names it.
    let mut caches: BTreeMap<String, ImaginationCache> = BTreeMap::new();
    let mut outputs = Vec::new();
    let mut reports: BTreeMap<&str, Report> = BTreeMap::new();
    for row in &selected {
        let settings = row.imagination.settings(row.memory)?;
        let weights = match row.weights {
            Checkpoint::Reality => &reality_weights,
            Checkpoint::Sali => &sali_weights,
        };
        let policy_memory = row.memory;
        let policy = LoadedPolicy::load(&weights.join("weights.safetensors"), &ctx.cfg, policy_memory, settings.gamma)?;
        let tree_key = tree_key(&settings);
        let tree = match row.memory {
            Memory::Reality => None,
            _ => Some(build_tree(&kit.weights, &settings, &ctx.data, args.seed)?),
        };
        let cache = caches.entry(tree_key).or_default();
        let before = cache.stats().trees;
        let imagination = tree.as_ref().map(|t| RunImagination { kit: &kit, tree: t, cache });
        let label = format!("{} ({})", row.name, settings.label());
        let spec = RunSpec { policy: &policy, settings: &settings, imagination, label: &label, snapshots: None };
        let (results, seconds) = run_episodes(&ctx, &connectivity, &spec, &episodes)?;
        let imagined_trees = cache.stats().trees - before;
        let dir = out.join(row.name);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let stem = match task {
            TaskKind::R2r => format!("submit_{}", args.split),
            TaskKind::Reverie => format!("submit_{}_reverie", args.split),
        };
        let sub_path = dir.join(format!("{stem}.json"));
        let json = sali_agent::submission_json(&results, &connectivity, task)?;
        crate::output::write(&sub_path, serde_json::to_string(&json)?.as_bytes())?;
        let sub = Submission::load(&sub_path, sali_eval::SubmissionFormat::Auto)?;
        let report = Evaluator::new(&connectivity, &annotations, visibility.as_ref())
            .evaluate(&sub, &EvalConfig { protocol: Protocol::Official, allow_jumps: false })?;
        let metrics = serde_json::to_value(JsonOutput {
            task: report.task,
            protocol: Protocol::Official,
            summary: &report.summary,
            warnings: report.warnings.len(),
            subsets: None,
        })?;
        crate::output::write(
            &dir.join(format!("metrics_{stem}.json")),
            serde_json::to_string_pretty(&metrics)?.as_bytes(),
        )?;
        eprintln!(
            "{:<13} SR {:.3} SPL {:.3}  {:.2} s/episode  ({} trees imagined)",
            row.name,
            report.summary.sr,
            report.summary.spl,
            seconds / episodes.len().max(1) as f64,
            imagined_trees
        );
        outputs.push((row, metrics, seconds / episodes.len().max(1) as f64, imagined_trees));
        reports.insert(row.name, report);
    }

    let reality = reports.get("reality").context("the reality row")?;
    let boot = BootstrapConfig { resamples: args.resamples, confidence: 0.95, unit: Unit::Path, seed: args.seed };
    let mut json_rows = Vec::new();
    for (row, metrics, spe, trees) in &outputs {
        let r = &reports[row.name];
        let sr = paired_difference(&reality.items, &r.items, |s| s.success, &boot)?;
        let spl = paired_difference(&reality.items, &r.items, |s| s.spl, &boot)?;
        json_rows.push(RowOut {
            name: row.name,
            flags: row.flags,
            metrics: metrics.clone(),
            seconds_per_episode: *spe,
            ci_vs_reality: CiOut { sr: [sr.lo, sr.hi], spl: [spl.lo, spl.hi], sr_diff: sr.diff, spl_diff: spl.diff },
            imagined_trees: *trees,
        });
    }
    let doc = serde_json::json!({
        "world": world.display().to_string(),
        "split": args.split,
        "task": task.name(),
        "episodes": episodes.len(),
        "bootstrap": boot,
        "reality_weights": reality_weights.display().to_string(),
        "sali_weights": sali_weights.display().to_string(),
        "rows": json_rows,
    });
    let text = serde_json::to_string_pretty(&doc)?;
    crate::output::write(&out.join("ablation.json"), text.as_bytes())?;
    let table = markdown(&json_rows, &reports, episodes.len(), &args.split, task, &boot);
    crate::output::write(&out.join("ablation.md"), table.as_bytes())?;
    if args.json {
        println!("{text}");
    } else {
        println!("{table}");
        println!("wrote {} and {}", out.join("ablation.md").display(), out.join("ablation.json").display());
    }
    Ok(())
}

/// Rows whose trees are the same share a cache: M, the cap and the two switches decide the tree.
fn tree_key(s: &ImaginationSettings) -> String {
    format!("M{} cap{} room{:?} wp{}", s.steps, s.max_imagined, s.room, s.waypoints_from_model)
}

fn markdown(
    rows: &[RowOut<'_>],
    reports: &BTreeMap<&str, Report>,
    episodes: usize,
    split: &str,
    task: TaskKind,
    boot: &BootstrapConfig,
) -> String {
    let reverie = task == TaskKind::Reverie;
    let mut s = format!(
        "{} {split}, {episodes} episodes; 95 % paired bootstrap intervals of the difference to `reality` \
         ({} draws over paths, seed {})\n\n",
        task.name(),
        boot.resamples,
        boot.seed
    );
    s.push_str("| row | flags | TL | NE | OSR | SR | SPL |");
    if reverie {
        s.push_str(" RGS | RGSPL |");
    }
    s.push_str(" ΔSR [95 % CI] | ΔSPL [95 % CI] | s / episode |\n|---|---|---:|---:|---:|---:|---:|");
    if reverie {
        s.push_str("---:|---:|");
    }
    s.push_str("---|---|---:|\n");
    let ci = |d: f64, i: [f64; 2]| format!("{:+.3} [{:+.3}, {:+.3}]", d, i[0], i[1]);
    for r in rows {
        let m = &reports[r.name].summary;
        s.push_str(&format!(
            "| {} | `{}` | {:.2} | {:.2} | {:.3} | {:.3} | {:.3} |",
            r.name, r.flags, m.tl, m.ne, m.osr, m.sr, m.spl
        ));
        if reverie {
            s.push_str(&format!(" {:.3} | {:.3} |", m.rgs.unwrap_or(f64::NAN), m.rgspl.unwrap_or(f64::NAN)));
        }
        s.push_str(&format!(
            " {} | {} | {:.2} |\n",
            ci(r.ci_vs_reality.sr_diff, r.ci_vs_reality.sr),
            ci(r.ci_vs_reality.spl_diff, r.ci_vs_reality.spl),
            r.seconds_per_episode
        ));
    }
    s
}

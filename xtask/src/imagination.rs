//! The imagination flags shared by `eval`, `ablate` and `train sali` (paper Tables 2–5), their checks, and the
//! models they load: the four imagination models, the view encoder and the tree.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use candle_core::Device;
use sali_agent::{ImaginationParts, MemoryMode};
use sali_env::{Split, ViewConfig, WorldData};
use sali_imagine::{ImaginationModels, ImaginationTree, NmsConfig, RoomRefinement, TreeConfig, WaypointSource};
use sali_policy::Gamma;
use sali_train::ImagineWeights;

use crate::features::{ViewEncoderRun, load_view_encoder};

/// Which memory the agent keeps (`--memory`, the paper's Table 2 rows).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Memory {
    /// Real nodes only (M = 0): DUET.
    Reality,
    /// Unvisited nodes carry imagined features only.
    Imagination,
    /// Real and imagined nodes (SALI).
    Hybrid,
}

impl Memory {
    pub fn mode(self) -> MemoryMode {
        match self {
            Memory::Reality => MemoryMode::Reality,
            Memory::Imagination => MemoryMode::Imagination,
            Memory::Hybrid => MemoryMode::Hybrid,
        }
    }
}

/// The paper's default run: M = 2, N̄ = 4, K = 2.
pub const DEFAULT_STEPS: usize = 2;
pub const DEFAULT_MAX_IMAGINED: usize = 4;
pub const DEFAULT_HISTORY: usize = 2;

/// Imagination flags (meaningful with `--memory imagination|hybrid`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ImaginationFlags {
    /// Imagination steps M per agent step (default 2).
    #[arg(long)]
    pub steps: Option<usize>,
    /// N̄: the most imagination nodes the memory keeps (default 4).
    #[arg(long)]
    pub max_imagined: Option<usize>,
    /// K: the real history frames imagination reads (default 2).
    #[arg(long)]
    pub history: Option<usize>,
    /// Imagined semantics without the room-type model's refinement (Table 4).
    #[arg(long)]
    pub no_room_model: bool,
    /// Next imagination positions in random directions at the training split's mean neighbour distance instead of
    /// the waypoint model's (Table 4).
    #[arg(long)]
    pub no_waypoint_model: bool,
    /// γ: `dynamic` (learned) or a fixed value in [0, 1] (Table 5 uses 0.5).
    #[arg(long, value_parser = parse_gamma)]
    pub gamma: Option<Gamma>,
    /// The imagination models (`cargo xtask train imagine`).
    #[arg(long, default_value = "fixtures/weights/imagine")]
    pub imagine_weights: PathBuf,
    /// The view encoder that made the real views' features (`cargo xtask train view-encoder`).
    #[arg(long, default_value = "fixtures/weights/view-encoder")]
    pub view_encoder: PathBuf,
}

fn parse_gamma(s: &str) -> Result<Gamma, String> {
    if s == "dynamic" {
        return Ok(Gamma::Dynamic);
    }
    match s.parse::<f32>() {
        Ok(g) if (0.0..=1.0).contains(&g) => Ok(Gamma::Fixed(g)),
        _ => Err(format!("`{s}` is neither `dynamic` nor a number in [0, 1]")),
    }
}

/// What the flags ask for, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImaginationSettings {
    pub memory: MemoryMode,
    pub steps: usize,
    pub max_imagined: usize,
    pub history: usize,
    pub room: RoomRefinement,
    pub waypoints_from_model: bool,
    pub gamma: Gamma,
}

impl ImaginationSettings {
    /// A short description for tables: `hybrid M=2 N=4 K=2`, plus the switches that differ from the default.
    pub fn label(&self) -> String {
        if self.memory == MemoryMode::Reality {
            return "reality".into();
        }
        let mut s = format!("{} M={} N={} K={}", self.memory.name(), self.steps, self.max_imagined, self.history);
        if self.room == RoomRefinement::Off {
            s.push_str(", no room model");
        }
        if !self.waypoints_from_model {
            s.push_str(", random waypoints");
        }
        if let Gamma::Fixed(g) = self.gamma {
            s.push_str(&format!(", fixed γ {g}"));
        }
        s
    }
}

impl ImaginationFlags {
    /// The settings of `memory` with these flags; flags that contradict the memory are an error.
    pub fn settings(&self, memory: Memory) -> anyhow::Result<ImaginationSettings> {
        if memory == Memory::Reality {
            let given: Vec<&str> = [
                ("--steps", self.steps.is_some()),
                ("--max-imagined", self.max_imagined.is_some()),
                ("--history", self.history.is_some()),
                ("--no-room-model", self.no_room_model),
                ("--no-waypoint-model", self.no_waypoint_model),
                ("--gamma", self.gamma.is_some()),
            ]
            .into_iter()
            .filter_map(|(f, on)| on.then_some(f))
            .collect();
            if !given.is_empty() {
                bail!("{} configure imagination, which `--memory reality` does not run", given.join(", "));
            }
        }
        let steps = self.steps.unwrap_or(DEFAULT_STEPS);
        let history = self.history.unwrap_or(DEFAULT_HISTORY);
        if memory != Memory::Reality && steps == 0 {
            bail!("--steps 0 imagines nothing: use `--memory reality`");
        }
        if history == 0 {
            bail!("--history 0: imagination needs at least one real frame");
        }
        Ok(ImaginationSettings {
            memory: memory.mode(),
            steps,
            max_imagined: self.max_imagined.unwrap_or(DEFAULT_MAX_IMAGINED),
            history,
            room: if self.no_room_model { RoomRefinement::Off } else { RoomRefinement::On },
            waypoints_from_model: !self.no_waypoint_model,
            gamma: self.gamma.unwrap_or(Gamma::Dynamic),
        })
    }
}

/// The loaded imagination: models, view encoder, and the tree of one setting.
pub struct ImaginationKit {
    pub weights: ImagineWeights,
    pub encoder: ViewEncoderRun,
    pub tree: ImaginationTree,
    pub views: ViewConfig,
}

/// Load the imagination models and the view encoder, and build the tree of `s` for `world` (the random-waypoint
/// ablation's distance is the mean neighbour distance of the world's training houses).
pub fn load_kit(
    root: &Path,
    flags: &ImaginationFlags,
    s: &ImaginationSettings,
    world: &WorldData,
    seed: u64,
) -> anyhow::Result<ImaginationKit> {
    let dir = root.join(&flags.imagine_weights);
    let weights = ImagineWeights::load(&dir, &Device::Cpu)
        .with_context(|| format!("loading the imagination models from {}", dir.display()))?;
    let encoder = load_view_encoder(&root.join(&flags.view_encoder))?;
    let tree = build_tree(&weights, s, world, seed)?;
    let enc = &encoder.cfg.encoder;
    let views = ViewConfig { width: enc.width, height: enc.height, vfov_degrees: encoder.cfg.data.vfov_degrees };
    Ok(ImaginationKit { weights, encoder, tree, views })
}

/// The tree of one setting over loaded models.
pub fn build_tree(
    weights: &ImagineWeights,
    s: &ImaginationSettings,
    world: &WorldData,
    seed: u64,
) -> anyhow::Result<ImaginationTree> {
    let nms = NmsConfig::default();
    let waypoints = if s.waypoints_from_model {
        WaypointSource::Model(nms)
    } else {
        let mean_distance_m = sali_train::mean_neighbour_distance(world, Split::Train)
            .context("the random-waypoint distance (mean neighbour distance of the training houses)")?;
        WaypointSource::Random { count: nms.max_predictions, mean_distance_m }
    };
    let ImaginationModels { inpaint, room, spade, waypoint } = weights.models();
    let models = ImaginationModels {
        inpaint,
        room: if s.room == RoomRefinement::On { room } else { None },
        spade,
        waypoint: if s.waypoints_from_model { waypoint } else { None },
    };
    let cfg =
        TreeConfig { steps: s.steps, history: s.history, per_step_cap: s.max_imagined, room: s.room, waypoints, seed };
    Ok(ImaginationTree::new(models, cfg)?)
}

impl ImaginationKit {
    /// The agent's imagination parts over this kit.
    pub fn parts<'a>(
        &'a self,
        tree: &'a ImaginationTree,
        cache: Option<&'a sali_agent::ImaginationCache>,
    ) -> ImaginationParts<'a> {
        ImaginationParts { tree, encoder: &self.encoder.model.encoder, views: self.views, cache }
    }
}

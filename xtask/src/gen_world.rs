//! `cargo xtask gen-world`: write a procedural Matterport-format world (connectivity, R2R, REVERIE, BBoxes, houses).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use sali_env::{Preset, World, WorldConfig, owned_files};

/// Flags of `gen-world`. Sizes left out take the preset's.
#[derive(Debug, Clone, clap::Args)]
pub struct GenWorldArgs {
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Master seed: the same seed writes the same bytes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// House and world sizes: `matterport` (Matterport-sized houses, a training-scale world: 100 train, 12
    /// val_unseen, 12 test houses) or `small` (4–9 rooms, 12 / 4 / 4 houses: tests and the committed fixture).
    #[arg(long, default_value = "matterport")]
    pub preset: Preset,
    /// Houses of train (their new paths form val_seen).
    #[arg(long)]
    pub train_houses: Option<usize>,
    /// Houses of val_unseen.
    #[arg(long)]
    pub val_unseen_houses: Option<usize>,
    /// Houses of test.
    #[arg(long)]
    pub test_houses: Option<usize>,
    /// R2R paths per house (three instructions each).
    #[arg(long)]
    pub paths_per_house: Option<usize>,
    /// R2R val_seen paths per training house.
    #[arg(long)]
    pub val_seen_paths_per_house: Option<usize>,
    /// REVERIE object goals per house.
    #[arg(long)]
    pub reverie_per_house: Option<usize>,
    /// Fewest edges on a path (R2R: 4).
    #[arg(long)]
    pub min_hops: Option<usize>,
    /// Most edges on a path (R2R: 6).
    #[arg(long)]
    pub max_hops: Option<usize>,
    /// Replace a world already in `--out`: overwrite its files and remove the world files this one does not write
    /// (scans no longer generated). Files that are not a world's (a README, panoramas) are always kept.
    #[arg(long)]
    pub force: bool,
}

impl GenWorldArgs {
    /// The world configuration the flags ask for.
    pub fn config(&self) -> WorldConfig {
        let mut config = WorldConfig { seed: self.seed, ..WorldConfig::preset(self.preset) };
        let set = |field: &mut usize, flag: Option<usize>| *field = flag.unwrap_or(*field);
        set(&mut config.train_houses, self.train_houses);
        set(&mut config.val_unseen_houses, self.val_unseen_houses);
        set(&mut config.test_houses, self.test_houses);
        set(&mut config.paths_per_house, self.paths_per_house);
        set(&mut config.val_seen_paths_per_house, self.val_seen_paths_per_house);
        set(&mut config.reverie_per_house, self.reverie_per_house);
        set(&mut config.episodes.hops[0], self.min_hops);
        set(&mut config.episodes.hops[1], self.max_hops);
        config
    }
}

/// Generate and write the world.
pub fn run(args: &GenWorldArgs) -> anyhow::Result<()> {
    let config = args.config();
    let started = Instant::now();
    // Refuse before the minutes of generation, not after.
    let existing = owned_files(&args.out).with_context(|| format!("reading {}", args.out.display()))?;
    if !existing.is_empty() && !args.force {
        bail!(
            "{} already holds a world ({} files: {}); pass --force to replace it (files this run does not write \
             are removed)",
            args.out.display(),
            existing.len(),
            summary(&existing.iter().collect::<Vec<_>>())
        );
    }
    // A bar on a terminal (indicatif hides it when stderr is not one, as in CI).
    let bar = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} houses, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(format!("generating {} houses", config.preset.name()));
    let on_house = |total: usize| {
        bar.set_length(total as u64);
        bar.inc(1);
    };
    let world = World::generate_with_progress(&config, &on_house).context("generating the world")?;
    bar.finish_and_clear();
    let new: BTreeSet<PathBuf> = world.files().into_iter().collect();
    let (overwritten, stale): (Vec<&PathBuf>, Vec<&PathBuf>) = existing.iter().partition(|f| new.contains(*f));
    world.write(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    for file in &stale {
        let path = args.out.join(file);
        std::fs::remove_file(&path).with_context(|| format!("removing the stale {}", path.display()))?;
    }
    if !existing.is_empty() {
        println!("replaced {} files and removed {} stale ones ({})", overwritten.len(), stale.len(), summary(&stale));
    }
    let r2r: usize = world.r2r.values().map(Vec::len).sum();
    let reverie: usize = world.reverie.values().map(Vec::len).sum();
    println!(
        "wrote {} {} houses, {} viewpoints, {r2r} R2R paths, {reverie} REVERIE goals to {} in {:.1} s",
        world.houses.len(),
        config.preset.name(),
        world.houses.iter().map(|h| h.graph.viewpoints.len()).sum::<usize>(),
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The first few of `files`, for a one-line message.
fn summary(files: &[&PathBuf]) -> String {
    let mut names: Vec<String> = files.iter().take(3).map(|f| Path::new(f).display().to_string()).collect();
    if files.len() > 3 {
        names.push(format!("and {} more", files.len() - 3));
    }
    if names.is_empty() { "none".to_string() } else { names.join(", ") }
}

//! A whole procedural dataset: houses in splits, their graphs, R2R and REVERIE episodes, object visibility, and the
//! writer of the official file layout (`cargo xtask gen-world`). Same seed ⇒ same bytes.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sali_eval::{BBoxesFile, R2rEpisode, ReverieEpisode, ViewpointRecord};

use crate::bboxes::{BBoxConfig, viewpoint_bboxes};
use crate::episodes::{EpisodeConfig, EpisodeCounts, PathSampler, Style, house_episodes};
use crate::error::{EnvError, Result, write_file};
use crate::house::{House, HouseConfig};
use crate::navgraph::{GraphConfig, NavGraph};
use crate::render::Scene;

/// A dataset split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Split {
    /// Training houses and paths.
    Train,
    /// New paths in the training houses.
    ValSeen,
    /// New houses.
    ValUnseen,
    /// New houses; written without goals, like the released test files.
    Test,
}

impl Split {
    /// Every split.
    pub const ALL: [Split; 4] = [Split::Train, Split::ValSeen, Split::ValUnseen, Split::Test];

    /// The file-name part (`R2R_<name>.json`).
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::ValSeen => "val_seen",
            Split::ValUnseen => "val_unseen",
            Split::Test => "test",
        }
    }
}

/// A family of house sizes and world sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// Houses of 4–9 rooms (~32 viewpoints per scan) and a world of 20 houses: tests and the committed fixture.
    #[default]
    Small,
    /// Houses of 14–26 rooms with corridors (~117 viewpoints per scan, as Matterport3D) and a training-scale world:
    /// 100 train houses (17 paths each, 5,100 instructions), 12 val_unseen and 12 test houses.
    Matterport,
}

impl Preset {
    /// Every preset.
    pub const ALL: [Preset; 2] = [Preset::Small, Preset::Matterport];

    /// The name `--preset` takes.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Small => "small",
            Preset::Matterport => "matterport",
        }
    }
}

impl std::str::FromStr for Preset {
    type Err = EnvError;

    fn from_str(s: &str) -> Result<Self> {
        Preset::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| EnvError::InvalidConfig {
            message: format!("unknown preset {s:?} (expected small or matterport)"),
        })
    }
}

/// Sizes of a generated world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldConfig {
    /// Master seed.
    pub seed: u64,
    /// The preset the house generator and the sizes below started from.
    pub preset: Preset,
    /// Houses of train (and val_seen).
    pub train_houses: usize,
    /// Houses of val_unseen.
    pub val_unseen_houses: usize,
    /// Houses of test.
    pub test_houses: usize,
    /// R2R paths per house in train, val_unseen and test.
    pub paths_per_house: usize,
    /// R2R paths per training house for val_seen.
    pub val_seen_paths_per_house: usize,
    /// REVERIE goals per house (val_seen: a third of it).
    pub reverie_per_house: usize,
    /// House generator.
    pub house: HouseConfig,
    /// Graph builder.
    pub graph: GraphConfig,
    /// Path sampler and instruction writer.
    pub episodes: EpisodeConfig,
    /// Visibility renderer.
    pub bboxes: BBoxConfig,
}

impl WorldConfig {
    /// The sizes and generator settings of a preset, seed 0.
    pub fn preset(preset: Preset) -> Self {
        match preset {
            Preset::Small => Self::default(),
            Preset::Matterport => Self {
                preset,
                train_houses: 100,
                val_unseen_houses: 12,
                test_houses: 12,
                paths_per_house: 17,
                val_seen_paths_per_house: 3,
                reverie_per_house: 8,
                house: HouseConfig::matterport(),
                ..Self::default()
            },
        }
    }

    /// Check that the configuration can produce a world: at least one house and one path per house, valid house
    /// and path settings. (Whether each house can hold paths that long is found while generating.)
    pub fn validate(&self) -> Result<()> {
        let bad = |message: String| Err(EnvError::InvalidConfig { message });
        if self.train_houses + self.val_unseen_houses + self.test_houses == 0 {
            return bad("nothing to generate: 0 houses in every split".into());
        }
        if self.paths_per_house == 0 {
            return bad("0 R2R paths per house: the world would have no episodes".into());
        }
        let [lo, hi] = self.episodes.hops;
        if lo == 0 || lo > hi || hi > 40 {
            return bad(format!("path hops {lo}–{hi}: need 1 ≤ min ≤ max ≤ 40"));
        }
        self.house.validate()
    }
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            preset: Preset::Small,
            train_houses: 12,
            val_unseen_houses: 4,
            test_houses: 4,
            paths_per_house: 12,
            val_seen_paths_per_house: 3,
            reverie_per_house: 6,
            house: HouseConfig::default(),
            graph: GraphConfig::default(),
            episodes: EpisodeConfig::default(),
            bboxes: BBoxConfig::default(),
        }
    }
}

/// The sizes of a written world (`world.json`), enough to regenerate it with the default generator settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct WorldManifest {
    /// Master seed.
    pub seed: u64,
    /// The preset (worlds written before presets existed are small).
    #[serde(default)]
    pub preset: Preset,
    /// Houses of train.
    pub train_houses: usize,
    /// Houses of val_unseen.
    pub val_unseen_houses: usize,
    /// Houses of test.
    pub test_houses: usize,
    /// R2R paths per house.
    pub paths_per_house: usize,
    /// R2R val_seen paths per training house.
    pub val_seen_paths_per_house: usize,
    /// REVERIE goals per house.
    pub reverie_per_house: usize,
}

impl WorldManifest {
    /// The manifest of a configuration.
    pub fn of(config: &WorldConfig) -> Self {
        Self {
            seed: config.seed,
            preset: config.preset,
            train_houses: config.train_houses,
            val_unseen_houses: config.val_unseen_houses,
            test_houses: config.test_houses,
            paths_per_house: config.paths_per_house,
            val_seen_paths_per_house: config.val_seen_paths_per_house,
            reverie_per_house: config.reverie_per_house,
        }
    }

    /// The configuration it describes (other settings at their preset's defaults).
    pub fn config(&self) -> WorldConfig {
        WorldConfig {
            seed: self.seed,
            preset: self.preset,
            train_houses: self.train_houses,
            val_unseen_houses: self.val_unseen_houses,
            test_houses: self.test_houses,
            paths_per_house: self.paths_per_house,
            val_seen_paths_per_house: self.val_seen_paths_per_house,
            reverie_per_house: self.reverie_per_house,
            ..WorldConfig::preset(self.preset)
        }
    }

    /// Read `world.json`.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = crate::error::read_file(path)?;
        serde_json::from_slice(&bytes).map_err(|e| EnvError::json(path, &e))
    }
}

/// One house of the world with what was derived from it.
#[derive(Debug, Clone)]
pub struct WorldHouse {
    /// Split of the house (train houses also hold val_seen paths).
    pub split: Split,
    /// The scene.
    pub house: House,
    /// Its navigation graph.
    pub graph: NavGraph,
    /// Its connectivity records.
    pub records: Vec<ViewpointRecord>,
}

/// A generated dataset.
#[derive(Debug, Clone)]
pub struct World {
    /// The configuration it came from.
    pub config: WorldConfig,
    /// Houses, train first.
    pub houses: Vec<WorldHouse>,
    /// R2R episodes per split (test with goals; [`World::write`] strips them).
    pub r2r: BTreeMap<Split, Vec<R2rEpisode>>,
    /// Instruction style per R2R instruction id (`"{path_id}_{k}"`).
    pub styles: BTreeMap<String, Style>,
    /// REVERIE episodes per split.
    pub reverie: BTreeMap<Split, Vec<ReverieEpisode>>,
    /// Merged visibility, `"{scan}_{viewpoint}" -> objId -> object`.
    pub bboxes: BBoxesFile,
}

/// SplitMix64: independent seeds for each house from one master seed.
fn mix(seed: u64, a: u64, b: u64) -> u64 {
    let mut z = seed ^ a.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ b.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn scan_id(rng: &mut ChaCha8Rng) -> String {
    const CHARS: &[u8] = b"0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz";
    (0..11).map(|_| char::from(CHARS[rng.random_range(0..CHARS.len())])).collect()
}

/// Paths of house `k` get ids `1000·(k+1) + j`.
const IDS_PER_HOUSE: u64 = 1000;

struct Generated {
    house: WorldHouse,
    bboxes: BBoxesFile,
    r2r: Vec<(Split, R2rEpisode, Vec<Style>)>,
    reverie: Vec<(Split, ReverieEpisode)>,
}

fn generate_house(config: &WorldConfig, index: usize, split: Split) -> Result<Generated> {
    let mut last_error = None;
    for attempt in 0..10u64 {
        let seed = mix(config.seed, index as u64, attempt);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scan = scan_id(&mut rng);
        let house = match House::generate(&scan, seed, &config.house) {
            Ok(h) => h,
            Err(e @ EnvError::Generation { .. }) => {
                last_error = Some(e);
                continue;
            }
            Err(e) => return Err(e),
        };
        let graph = match NavGraph::build(&house, mix(seed, 1, 0), &config.graph) {
            Ok(g) if g.viewpoints.len() >= 8 => g,
            Ok(g) => {
                last_error = Some(EnvError::Generation {
                    scan: scan.clone(),
                    message: format!("only {} connected viewpoints", g.viewpoints.len()),
                });
                continue;
            }
            Err(e @ EnvError::Generation { .. }) => {
                last_error = Some(e);
                continue;
            }
            Err(e) => return Err(e),
        };
        let records = graph.records(&house);
        let scan_graph = sali_eval::ScanGraph::from_records(&scan, &records, Path::new("<memory>"))?;
        let scene = Scene::new(&house);
        let mut bboxes = BBoxesFile::new();
        for vp in &graph.viewpoints {
            let objects = viewpoint_bboxes(&scene, &house, vp.position, &config.bboxes)?;
            bboxes.insert(format!("{scan}_{}", vp.id), objects);
        }
        let sampler = PathSampler::new(&graph, scan_graph);
        let mut ids = (1..IDS_PER_HOUSE).map(|j| IDS_PER_HOUSE * (index as u64 + 1) + j);
        let mut used = BTreeSet::new();
        let mut r2r = Vec::new();
        let mut reverie = Vec::new();
        let mut add = |split: Split, counts: EpisodeCounts, salt: u64, used: &mut BTreeSet<(usize, usize)>| {
            let eps = house_episodes(
                &house,
                &graph,
                &sampler,
                &bboxes,
                counts,
                &config.episodes,
                mix(seed, 2, salt),
                &mut ids,
                used,
            );
            let short = (eps.r2r.len() < counts.r2r).then_some(("R2R paths", eps.r2r.len(), counts.r2r)).or((eps
                .reverie
                .len()
                < counts.reverie)
                .then_some(("REVERIE goals", eps.reverie.len(), counts.reverie)));
            r2r.extend(eps.r2r.into_iter().map(|(e, s)| (split, e, s)));
            reverie.extend(eps.reverie.into_iter().map(|e| (split, e)));
            short
        };
        let main = EpisodeCounts { r2r: config.paths_per_house, reverie: config.reverie_per_house };
        let mut short = add(split, main, 0, &mut used);
        if split == Split::Train {
            let seen =
                EpisodeCounts { r2r: config.val_seen_paths_per_house, reverie: config.reverie_per_house.div_ceil(3) };
            short = short.or(add(Split::ValSeen, seen, 1, &mut used));
        }
        if let Some((what, got, wanted)) = short {
            let [lo, hi] = config.episodes.hops;
            last_error = Some(EnvError::Generation {
                scan: scan.clone(),
                message: format!(
                    "only {got} of {wanted} {what} of {lo}–{hi} hops fit in its {} viewpoints",
                    graph.viewpoints.len()
                ),
            });
            continue;
        }
        return Ok(Generated { house: WorldHouse { split, house, graph, records }, bboxes, r2r, reverie });
    }
    Err(last_error
        .unwrap_or_else(|| EnvError::Generation { scan: format!("house {index}"), message: "no attempt made".into() }))
}

impl World {
    /// Generate a world; houses are built in parallel, the result does not depend on the thread count.
    pub fn generate(config: &WorldConfig) -> Result<World> {
        Self::generate_with_progress(config, &|_| {})
    }

    /// [`World::generate`], calling `on_house(total)` as each house is done (from any thread, in any order), so a
    /// caller can show progress over `total` houses.
    pub fn generate_with_progress(config: &WorldConfig, on_house: &(dyn Fn(usize) + Sync)) -> Result<World> {
        config.validate()?;
        let mut plan = Vec::new();
        for (split, n) in [
            (Split::Train, config.train_houses),
            (Split::ValUnseen, config.val_unseen_houses),
            (Split::Test, config.test_houses),
        ] {
            for _ in 0..n {
                plan.push(split);
            }
        }
        let total = plan.len();
        let generated: Vec<Generated> = plan
            .par_iter()
            .enumerate()
            .map(|(i, &split)| generate_house(config, i, split).inspect(|_| on_house(total)))
            .collect::<Result<_>>()?;
        let mut world = World {
            config: *config,
            houses: Vec::new(),
            r2r: Split::ALL.iter().map(|&s| (s, Vec::new())).collect(),
            styles: BTreeMap::new(),
            reverie: Split::ALL.iter().map(|&s| (s, Vec::new())).collect(),
            bboxes: BBoxesFile::new(),
        };
        let mut scans = BTreeSet::new();
        for g in generated {
            if !scans.insert(g.house.house.scan.clone()) {
                return Err(EnvError::Generation {
                    scan: g.house.house.scan.clone(),
                    message: "scan id generated twice".into(),
                });
            }
            world.bboxes.extend(g.bboxes);
            for (split, ep, styles) in g.r2r {
                for (k, s) in styles.into_iter().enumerate() {
                    world.styles.insert(format!("{}_{k}", ep.path_id), s);
                }
                world.r2r.entry(split).or_default().push(ep);
            }
            for (split, ep) in g.reverie {
                world.reverie.entry(split).or_default().push(ep);
            }
            world.houses.push(g.house);
        }
        Ok(world)
    }

    /// The house of a scan.
    pub fn house(&self, scan: &str) -> Option<&WorldHouse> {
        self.houses.iter().find(|h| h.house.scan == scan)
    }

    /// R2R test episodes as released: the start viewpoint only, no distance.
    fn released_r2r(&self, split: Split) -> Vec<R2rEpisode> {
        let eps = self.r2r.get(&split).cloned().unwrap_or_default();
        if split != Split::Test {
            return eps;
        }
        eps.into_iter()
            .map(|e| R2rEpisode { distance: None, path: e.path.into_iter().take(1).collect(), ..e })
            .collect()
    }

    /// REVERIE test episodes as released: no goal, no path id, no object.
    fn released_reverie(&self, split: Split) -> Vec<ReverieEpisode> {
        let eps = self.reverie.get(&split).cloned().unwrap_or_default();
        if split != Split::Test {
            return eps;
        }
        eps.into_iter()
            .map(|e| ReverieEpisode {
                distance: None,
                ix: None,
                instructions_l: None,
                obj_id: None,
                id: released_id(&e),
                path_id: None,
                path: e.path.into_iter().take(1).collect(),
                ..e
            })
            .collect()
    }

    /// REVERIE's test goals as the evaluation server keeps them: every goal field, under the id of the released
    /// episode (its path id; `{path}_{object}` would not match the instruction ids an agent writes).
    fn reverie_test_goals(&self) -> Vec<ReverieEpisode> {
        let eps = self.reverie.get(&Split::Test).cloned().unwrap_or_default();
        eps.into_iter().map(|e| ReverieEpisode { id: released_id(&e), ..e }).collect()
    }

    /// The files [`World::write`] writes, relative to its directory, sorted.
    pub fn files(&self) -> Vec<PathBuf> {
        let mut files = vec![PathBuf::from("connectivity/scans.txt"), PathBuf::from("reverie/BBoxes.json")];
        for h in &self.houses {
            let scan = &h.house.scan;
            files.push(Path::new("connectivity").join(format!("{scan}_connectivity.json")));
            files.push(Path::new("houses").join(format!("{scan}.json")));
        }
        for split in Split::ALL {
            files.push(Path::new("r2r").join(format!("R2R_{}.json", split.name())));
            files.push(Path::new("reverie").join(format!("REVERIE_{}.json", split.name())));
        }
        files.push(Path::new(TEST_GOALS_DIR).join("R2R_test.json"));
        files.push(Path::new(TEST_GOALS_DIR).join("REVERIE_test.json"));
        files.push(PathBuf::from("world.json"));
        files.sort();
        files
    }

    /// Write the official layout under `dir`: `connectivity/<scan>_connectivity.json` + `scans.txt`,
    /// `r2r/R2R_<split>.json`, `reverie/REVERIE_<split>.json` + `reverie/BBoxes.json`, `houses/<scan>.json`; and
    /// the test split with its goals under [`TEST_GOALS_DIR`], the copy an evaluation server keeps (agents read
    /// the released test files; only scoring reads this one).
    pub fn write(&self, dir: &Path) -> Result<()> {
        let json = |v: &dyn erased::Json| v.bytes();
        let mut scans: Vec<&str> = Vec::new();
        for h in &self.houses {
            let scan = &h.house.scan;
            scans.push(scan);
            write_file(&dir.join("connectivity").join(format!("{scan}_connectivity.json")), &json(&h.records))?;
            h.house.save(&dir.join("houses").join(format!("{scan}.json")))?;
        }
        scans.sort_unstable();
        let mut list = scans.join("\n");
        list.push('\n');
        write_file(&dir.join("connectivity").join("scans.txt"), list.as_bytes())?;
        for split in Split::ALL {
            write_file(&dir.join("r2r").join(format!("R2R_{}.json", split.name())), &json(&self.released_r2r(split)))?;
            write_file(
                &dir.join("reverie").join(format!("REVERIE_{}.json", split.name())),
                &json(&self.released_reverie(split)),
            )?;
        }
        write_file(&dir.join("reverie").join("BBoxes.json"), &json(&self.bboxes))?;
        let goals = dir.join(TEST_GOALS_DIR);
        write_file(&goals.join("R2R_test.json"), &json(&self.r2r.get(&Split::Test).cloned().unwrap_or_default()))?;
        write_file(&goals.join("REVERIE_test.json"), &json(&self.reverie_test_goals()))?;
        let mut manifest = serde_json::to_vec_pretty(&WorldManifest::of(&self.config)).unwrap_or_default();
        manifest.push(b'\n');
        write_file(&dir.join("world.json"), &manifest)
    }
}

/// The id a REVERIE test episode is released under: its path id (the goal's `{path}_{object}` would name the object).
fn released_id(e: &ReverieEpisode) -> String {
    e.path_id.map_or(e.id.clone(), |p| p.to_string())
}

/// The folder of a world that holds its test split with goals (`R2R_test.json`, `REVERIE_test.json`): what an
/// evaluation server keeps to score test submissions.
pub const TEST_GOALS_DIR: &str = "test_goals";

/// The files under `dir` of the kinds a world writes, relative to `dir`, sorted: `world.json`,
/// `connectivity/{<scan>_connectivity.json, scans.txt}`, `houses/*.json`, `r2r/R2R_*.json`,
/// `reverie/{REVERIE_*.json, BBoxes.json}`, `test_goals/{R2R,REVERIE}_test.json`, and temporaries an interrupted write left there. Anything else (a README,
/// rendered panoramas) is not the world's, and `gen-world` leaves it alone. A missing `dir` owns nothing.
pub fn owned_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut owned = Vec::new();
    let mut scan_dir = |sub: &str, owns: &dyn Fn(&str) -> bool| -> Result<()> {
        let path = dir.join(sub);
        let entries = match std::fs::read_dir(&path) {
            Ok(entries) => entries,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(EnvError::io(&path, e)),
        };
        for entry in entries {
            let entry = entry.map_err(|e| EnvError::io(&path, e))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let temporary = name.starts_with('.') && name.contains(".tmp-");
            if entry.path().is_file() && (owns(&name) || temporary) {
                owned.push(Path::new(sub).join(name));
            }
        }
        Ok(())
    };
    scan_dir("", &|n| n == "world.json")?;
    scan_dir("connectivity", &|n| n == "scans.txt" || n.ends_with("_connectivity.json"))?;
    scan_dir("houses", &|n| n.ends_with(".json"))?;
    scan_dir("r2r", &|n| n.starts_with("R2R_") && n.ends_with(".json"))?;
    scan_dir("reverie", &|n| n == "BBoxes.json" || (n.starts_with("REVERIE_") && n.ends_with(".json")))?;
    scan_dir(TEST_GOALS_DIR, &|n| n == "R2R_test.json" || n == "REVERIE_test.json")?;
    owned.sort();
    Ok(owned)
}

/// Compact JSON bytes with a trailing newline, for any serialisable value.
mod erased {
    pub trait Json {
        fn bytes(&self) -> Vec<u8>;
    }
    impl<T: serde::Serialize> Json for T {
        fn bytes(&self) -> Vec<u8> {
            let mut b = serde_json::to_vec(self).unwrap_or_default();
            b.push(b'\n');
            b
        }
    }
}

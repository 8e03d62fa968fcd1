//! Dataset statistics, computed the same way for a procedural world and for the real Matterport/R2R/REVERIE files,
//! and printed side by side as a markdown table.

use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::path::{Path, PathBuf};

use sali_eval::{Connectivity, R2rEpisode};

use crate::error::{EnvError, Result, read_file};
use crate::house::House;

/// Where a dataset's files are.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetPaths {
    /// Directory of `<scan>_connectivity.json`.
    pub connectivity: PathBuf,
    /// R2R files with full paths (train, val_seen, val_unseen).
    pub r2r: Vec<PathBuf>,
    /// REVERIE `BBoxes.json`, when there is one.
    pub bboxes: Option<PathBuf>,
    /// `houses/` of a procedural world, when there is one.
    pub houses: Option<PathBuf>,
}

impl DatasetPaths {
    /// The layout [`crate::world::World::write`] produces.
    pub fn procedural(dir: &Path) -> Self {
        Self {
            connectivity: dir.join("connectivity"),
            r2r: ["train", "val_seen", "val_unseen"]
                .iter()
                .map(|s| dir.join("r2r").join(format!("R2R_{s}.json")))
                .collect(),
            bboxes: Some(dir.join("reverie").join("BBoxes.json")),
            houses: Some(dir.join("houses")),
        }
    }

    /// The layout of `shared/data` (real Matterport connectivity, R2R and REVERIE files).
    pub fn real(dir: &Path) -> Self {
        Self {
            connectivity: dir.join("matterport").join("connectivity"),
            r2r: ["train", "val_seen", "val_unseen"]
                .iter()
                .map(|s| dir.join("r2r").join(format!("R2R_{s}.json")))
                .collect(),
            bboxes: Some(dir.join("reverie").join("BBoxes.json")),
            houses: None,
        }
    }
}

/// The numbers of one dataset.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DatasetStats {
    /// Scans with a connectivity file.
    pub scans: usize,
    /// Mean graph nodes per scan.
    pub viewpoints_per_scan: f64,
    /// Mean node degree.
    pub mean_degree: f64,
    /// Mean edge length, metres.
    pub mean_edge: f64,
    /// R2R episodes counted.
    pub paths: usize,
    /// Mean viewpoints per path.
    pub path_viewpoints: f64,
    /// Mean path length (graph distance along the path), metres.
    pub path_metres: f64,
    /// Mean words per instruction.
    pub instruction_words: f64,
    /// Standard deviation of words per instruction.
    pub instruction_words_sd: f64,
    /// Distinct lower-cased words in all instructions.
    pub vocabulary: usize,
    /// Mean distinct object names visible within 3 m of a viewpoint (REVERIE `BBoxes.json`).
    pub objects_per_viewpoint: Option<f64>,
    /// Mean distinct mpcat40 classes of furniture per room (procedural houses only).
    pub classes_per_room: Option<f64>,
    /// Mean rooms per house (procedural houses only).
    pub rooms_per_house: Option<f64>,
    /// Mean distinct rooms a path's viewpoints stand in (procedural houses only: real region labels are not in the
    /// shared data).
    pub rooms_per_path: Option<f64>,
    /// Mean room terms (paper lexicon) per instruction: the measure of rooms per path both datasets have.
    pub room_terms_per_instruction: f64,
    /// Fractions of instructions in the paper's subsets S1, S2, S3.
    pub subsets: [f64; 3],
}

/// Every `houses/*.json` of a procedural world, in file-name order.
pub fn load_houses(dir: &Path) -> Result<Vec<House>> {
    let entries = std::fs::read_dir(dir).map_err(|e| EnvError::io(dir, e))?;
    let mut files: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    files.sort();
    files.iter().filter(|f| f.extension().is_some_and(|e| e == "json")).map(|f| House::load(f)).collect()
}

fn words(text: &str) -> impl Iterator<Item = String> + '_ {
    text.split(|c: char| !c.is_alphanumeric() && c != '\'').filter(|w| !w.is_empty()).map(str::to_lowercase)
}

impl DatasetStats {
    /// Compute the statistics of a dataset.
    pub fn compute(paths: &DatasetPaths) -> Result<DatasetStats> {
        let connectivity = Connectivity::load_all(&paths.connectivity)?;
        let houses: BTreeMap<String, House> = match paths.houses.as_ref().filter(|p| p.is_dir()) {
            Some(dir) => load_houses(dir)?.into_iter().map(|h| (h.scan.clone(), h)).collect(),
            None => BTreeMap::new(),
        };
        let mut s = DatasetStats::default();
        let (mut nodes, mut degree, mut edges, mut length) = (0usize, 0usize, 0usize, 0.0);
        for g in connectivity.graphs() {
            s.scans += 1;
            nodes += g.len();
            for v in 0..g.len() as u32 {
                degree += g.neighbors(v).len();
                for &(u, w) in g.neighbors(v) {
                    if u > v {
                        edges += 1;
                        length += w;
                    }
                }
            }
        }
        s.viewpoints_per_scan = nodes as f64 / s.scans.max(1) as f64;
        s.mean_degree = degree as f64 / nodes.max(1) as f64;
        s.mean_edge = length / edges.max(1) as f64;

        let mut vocabulary = HashSet::new();
        let (mut n_words, mut n_instr, mut vps, mut metres, mut subsets) = (0usize, 0usize, 0usize, 0.0, [0usize; 3]);
        let (mut room_terms, mut path_rooms, mut paths_in_houses) = (0usize, 0usize, 0usize);
        let mut squared_words = 0.0f64;
        for file in &paths.r2r {
            let bytes = read_file(file)?;
            let episodes: Vec<R2rEpisode> = serde_json::from_slice(&bytes).map_err(|e| EnvError::json(file, &e))?;
            for ep in episodes {
                s.paths += 1;
                vps += ep.path.len();
                if let Ok(g) = connectivity.graph(&ep.scan) {
                    if let Some(house) = houses.get(&ep.scan) {
                        let rooms: BTreeSet<u32> = ep
                            .path
                            .iter()
                            .filter_map(|v| g.index_of(v))
                            .filter_map(|i| house.room_at([g.position(i)[0], g.position(i)[1]]).map(|r| r.id))
                            .collect();
                        path_rooms += rooms.len();
                        paths_in_houses += 1;
                    }
                    for pair in ep.path.windows(2) {
                        if let (Some(a), Some(b)) = (g.index_of(&pair[0]), g.index_of(&pair[1])) {
                            let pa = g.position(a);
                            let pb = g.position(b);
                            metres +=
                                ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2)).sqrt();
                        }
                    }
                }
                for text in &ep.instructions {
                    n_instr += 1;
                    let before = n_words;
                    for w in words(text) {
                        n_words += 1;
                        vocabulary.insert(w);
                    }
                    squared_words += ((n_words - before) as f64).powi(2);
                    room_terms += sali_eval::subsets::count_terms(text).rooms;
                    for subset in sali_eval::subsets::classify(text) {
                        subsets[sali_eval::subsets::Subset::ALL.iter().position(|&x| x == subset).unwrap_or(0)] += 1;
                    }
                }
            }
        }
        s.path_viewpoints = vps as f64 / s.paths.max(1) as f64;
        s.path_metres = metres / s.paths.max(1) as f64;
        s.instruction_words = n_words as f64 / n_instr.max(1) as f64;
        s.instruction_words_sd =
            (squared_words / n_instr.max(1) as f64 - s.instruction_words * s.instruction_words).max(0.0).sqrt();
        s.vocabulary = vocabulary.len();
        s.subsets = subsets.map(|c| c as f64 / n_instr.max(1) as f64);
        s.room_terms_per_instruction = room_terms as f64 / n_instr.max(1) as f64;
        s.rooms_per_path = (paths_in_houses > 0).then(|| path_rooms as f64 / paths_in_houses as f64);

        if let Some(path) = paths.bboxes.as_ref().filter(|p| p.is_file()) {
            let bytes = read_file(path)?;
            let file: sali_eval::BBoxesFile = serde_json::from_slice(&bytes).map_err(|e| EnvError::json(path, &e))?;
            let total: usize = file
                .values()
                .map(|objects| {
                    objects
                        .values()
                        .filter(|o| !o.visible_pos.is_empty())
                        .map(|o| o.name.as_str())
                        .collect::<BTreeSet<_>>()
                        .len()
                })
                .sum();
            s.objects_per_viewpoint = Some(total as f64 / file.len().max(1) as f64);
        }
        if !houses.is_empty() {
            let (mut rooms, mut classes) = (0usize, 0usize);
            for house in houses.values() {
                for room in &house.rooms {
                    rooms += 1;
                    classes += house
                        .objects
                        .iter()
                        .filter(|o| o.room == room.id && o.name != "door" && o.name != "window")
                        .map(|o| o.category)
                        .collect::<BTreeSet<_>>()
                        .len();
                }
            }
            s.classes_per_room = Some(classes as f64 / rooms.max(1) as f64);
            s.rooms_per_house = Some(rooms as f64 / houses.len() as f64);
        }
        Ok(s)
    }
}

/// A markdown table of `ours` against `real` (either may be absent).
pub fn markdown_table(ours: Option<&DatasetStats>, real: Option<&DatasetStats>) -> String {
    let cell = |s: Option<&DatasetStats>, f: &dyn Fn(&DatasetStats) -> String| s.map_or("—".to_owned(), f);
    let opt = |v: Option<f64>| v.map_or("n/a".to_owned(), |x| format!("{x:.2}"));
    type Row<'a> = (&'a str, Box<dyn Fn(&DatasetStats) -> String>);
    let rows: Vec<Row> = vec![
        ("scans", Box::new(|s| s.scans.to_string())),
        ("viewpoints per scan", Box::new(|s| format!("{:.1}", s.viewpoints_per_scan))),
        ("mean degree", Box::new(|s| format!("{:.2}", s.mean_degree))),
        ("mean edge length (m)", Box::new(|s| format!("{:.2}", s.mean_edge))),
        ("R2R paths (train+val)", Box::new(|s| s.paths.to_string())),
        ("viewpoints per path", Box::new(|s| format!("{:.2}", s.path_viewpoints))),
        ("path length (m)", Box::new(|s| format!("{:.2}", s.path_metres))),
        (
            "words per instruction (mean ± sd)",
            Box::new(|s| format!("{:.1} ± {:.1}", s.instruction_words, s.instruction_words_sd)),
        ),
        ("vocabulary size", Box::new(|s| s.vocabulary.to_string())),
        (
            "S1 / S2 / S3 share (%)",
            Box::new(|s| {
                format!("{:.1} / {:.1} / {:.1}", 100.0 * s.subsets[0], 100.0 * s.subsets[1], 100.0 * s.subsets[2])
            }),
        ),
        ("object names within 3 m of a viewpoint", Box::new(move |s| opt(s.objects_per_viewpoint))),
        ("furniture classes per room", Box::new(move |s| opt(s.classes_per_room))),
        ("rooms per house", Box::new(move |s| opt(s.rooms_per_house))),
        ("rooms a path stands in", Box::new(move |s| opt(s.rooms_per_path))),
        ("room terms per instruction", Box::new(|s| format!("{:.2}", s.room_terms_per_instruction))),
    ];
    let mut out = String::from("| statistic | procedural world | real Matterport / R2R / REVERIE |\n|---|---|---|\n");
    for (name, f) in &rows {
        out.push_str(&format!("| {name} | {} | {} |\n", cell(ours, f.as_ref()), cell(real, f.as_ref())));
    }
    out
}

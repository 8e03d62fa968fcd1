//! R2R and REVERIE annotation files, REVERIE object visibility (`BBoxes.json`), and the instruction ids each
//! protocol expects.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result, parse_json, read_file};
use rustc_hash::{FxHashMap, FxHashSet};

/// One entry of `R2R_<split>.json` (the schema of the released files; test episodes have no `distance`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct R2rEpisode {
    /// Length of `path` in metres, as released (not used by the evaluators).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distance: Option<f64>,
    /// Scan id.
    pub scan: String,
    /// Path id; instruction ids are `"{path_id}_{k}"`.
    pub path_id: u64,
    /// Annotated path, start first; the goal is its last viewpoint.
    pub path: Vec<String>,
    /// Start heading in radians.
    pub heading: f64,
    /// The instructions (three in R2R; a few episodes have four).
    pub instructions: Vec<String>,
}

/// One entry of `REVERIE_<split>.json` (v1, the version DUET uses). Test entries lack the goal fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReverieEpisode {
    /// Length of `path` in metres, as released.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distance: Option<f64>,
    /// Index in the release (unused).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ix: Option<u64>,
    /// Scan id.
    pub scan: String,
    /// Start heading in radians.
    pub heading: f64,
    /// Detailed (R2R-like) instructions of the same path, when the release has them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instructions_l: Option<Vec<String>>,
    /// Path id of the underlying R2R-style path.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_id: Option<u64>,
    /// Target object id (an instance id of the scan).
    #[serde(default, rename = "objId", skip_serializing_if = "Option::is_none")]
    pub obj_id: Option<u64>,
    /// Annotated path to a viewpoint from which the object is visible.
    pub path: Vec<String>,
    /// `"{path_id}_{objId}"`; instruction ids are `"{id}_{k}"`.
    pub id: String,
    /// The high-level instructions.
    pub instructions: Vec<String>,
}

/// One object seen from one viewpoint in `BBoxes.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BBoxObject {
    /// Fine-grained object name (may contain `#`, as Matterport's category names do).
    pub name: String,
    /// Indices (0..36) of the discrete views in which the object is visible.
    pub visible_pos: Vec<u32>,
    /// One `[x, y, w, h]` box per entry of `visible_pos`, in 640×480 view pixels.
    pub bbox2d: Vec<[i64; 4]>,
}

/// `BBoxes.json` as DUET merges it: `"{scan}_{viewpoint}" -> objId -> object`.
pub type BBoxesFile = BTreeMap<String, BTreeMap<String, BBoxObject>>;

/// Which objects are visible from which viewpoint (objects with a non-empty `visible_pos` only, as both evaluators).
#[derive(Debug, Clone, Default)]
pub struct ObjectVisibility {
    /// `(scan, viewpoint)` -> visible object ids.
    by_viewpoint: HashMap<(String, String), HashSet<String>>,
    /// `(scan, objId)` -> number of viewpoints it is visible from.
    viewpoint_count: HashMap<(String, String), usize>,
}

#[derive(Deserialize)]
struct LeanObject {
    visible_pos: Vec<serde::de::IgnoredAny>,
}

impl ObjectVisibility {
    /// Load a merged `BBoxes.json`.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = read_file(path)?;
        Self::from_json_bytes(path, &bytes)
    }

    /// Parse the bytes of a merged `BBoxes.json` (`path` names it in errors).
    pub fn from_json_bytes(path: &Path, bytes: &[u8]) -> Result<Self> {
        let file: HashMap<String, HashMap<String, LeanObject>> = parse_json(path, bytes)?;
        let mut vis = Self::default();
        for (key, objects) in file {
            let Some((scan, viewpoint)) = key.split_once('_') else {
                return Err(EvalError::Format {
                    path: path.to_owned(),
                    message: format!("key {key:?} is not of the form <scan>_<viewpoint>"),
                });
            };
            let visible = objects.into_iter().filter(|(_, o)| !o.visible_pos.is_empty()).map(|(id, _)| id);
            vis.insert(scan, viewpoint, visible);
        }
        Ok(vis)
    }

    /// Build from an in-memory [`BBoxesFile`].
    pub fn from_file(file: &BBoxesFile) -> Self {
        let mut vis = Self::default();
        for (key, objects) in file {
            if let Some((scan, viewpoint)) = key.split_once('_') {
                let visible = objects.iter().filter(|(_, o)| !o.visible_pos.is_empty()).map(|(id, _)| id.clone());
                vis.insert(scan, viewpoint, visible);
            }
        }
        vis
    }

    fn insert(&mut self, scan: &str, viewpoint: &str, visible: impl Iterator<Item = String>) {
        let set = self.by_viewpoint.entry((scan.to_owned(), viewpoint.to_owned())).or_default();
        for id in visible {
            if set.insert(id.clone()) {
                *self.viewpoint_count.entry((scan.to_owned(), id)).or_default() += 1;
            }
        }
    }

    /// Whether `obj_id` is visible from `viewpoint` of `scan`.
    pub fn is_visible(&self, scan: &str, viewpoint: &str, obj_id: &str) -> bool {
        self.by_viewpoint.get(&(scan.to_owned(), viewpoint.to_owned())).is_some_and(|set| set.contains(obj_id))
    }

    /// Number of viewpoints from which `obj_id` of `scan` is visible.
    pub fn viewpoints_seeing(&self, scan: &str, obj_id: &str) -> usize {
        self.viewpoint_count.get(&(scan.to_owned(), obj_id.to_owned())).copied().unwrap_or(0)
    }
}

/// Which task an annotation file belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// Room-to-Room: reach the goal viewpoint (within 3 m).
    R2r,
    /// REVERIE: reach a viewpoint that sees the target object, and name the object.
    Reverie,
}

/// One scorable instruction: an instruction id with its episode's ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Instruction {
    /// `"{path_id}_{k}"` (R2R) or `"{path_id}_{objId}_{k}"` (REVERIE).
    pub instr_id: String,
    /// Scan id.
    pub scan: Arc<str>,
    /// Annotated path (start first), shared by the instructions of an episode.
    pub path: Arc<[String]>,
    /// Instruction text (empty when the id has no instruction, see [`Annotations::official_ids`]).
    pub text: Arc<str>,
    /// REVERIE target object id.
    pub obj_id: Option<Arc<str>>,
}

/// The instructions of one or more annotation files, under both protocols' id rules.
#[derive(Debug, Clone)]
pub struct Annotations {
    task: Task,
    /// Ids the official evaluator expects, in file order.
    official: Vec<String>,
    /// Ids DUET builds (every instruction with a gt path), in file order.
    duet: Vec<String>,
    /// Ground truth by instruction id (official and DUET ids share one table; they coincide where both exist).
    by_id: FxHashMap<String, Instruction>,
}

impl Annotations {
    /// R2R episodes. Official ids are `{path_id}_{0,1,2}` (Matterport3DSimulator hard-codes three, so a fourth
    /// instruction is never scored); DUET ids are `{path_id}_{k}` for every instruction of a path of at least two
    /// viewpoints.
    pub fn r2r(episodes: &[R2rEpisode]) -> Self {
        Self::r2r_from(episodes.iter().map(|ep| (ep.scan.as_str(), ep.path_id, &ep.path[..], &ep.instructions[..])))
    }

    /// [`Self::r2r`] over `(scan, path_id, path, instructions)` of each episode, borrowed from whichever reader.
    fn r2r_from<'e, S: AsRef<str> + 'e>(episodes: impl Iterator<Item = (&'e str, u64, &'e [S], &'e [S])>) -> Self {
        let mut ann = Self::empty(Task::R2r);
        let ids = 3 * episodes.size_hint().0;
        ann.official.reserve(ids);
        ann.duet.reserve(ids);
        ann.by_id.reserve(ids);
        let mut scans: FxHashMap<&str, Arc<str>> = FxHashMap::default();
        // The official evaluator keys gt by path_id, so a later episode with the same path_id replaces an earlier one.
        for (scan, path_id, path, instructions) in episodes {
            let scan = scans.entry(scan).or_insert_with(|| scan.into()).clone();
            let path: Arc<[String]> = path.iter().map(|vp| vp.as_ref().to_owned()).collect();
            let scorable_by_duet = path.len() > 1;
            for k in 0..instructions.len().max(3) {
                let instr_id = format!("{path_id}_{k}");
                if k < 3 {
                    ann.official.push(instr_id.clone());
                }
                if scorable_by_duet && k < instructions.len() {
                    ann.duet.push(instr_id.clone());
                }
                let text: Arc<str> = instructions.get(k).map_or("", S::as_ref).into();
                let ins = Instruction {
                    instr_id: instr_id.clone(),
                    scan: scan.clone(),
                    path: path.clone(),
                    text,
                    obj_id: None,
                };
                ann.by_id.insert(instr_id, ins);
            }
        }
        ann.dedup_ids();
        ann
    }

    /// REVERIE episodes. Both evaluators use `{id}_{k}` for every instruction, `id = "{path_id}_{objId}"`; only
    /// episodes with a target object can be scored.
    pub fn reverie(episodes: &[ReverieEpisode]) -> Self {
        let mut ann = Self::empty(Task::Reverie);
        for ep in episodes {
            let Some(obj_id) = ep.obj_id else { continue };
            let scan: Arc<str> = ep.scan.as_str().into();
            let path: Arc<[String]> = ep.path.as_slice().into();
            let obj_id: Arc<str> = obj_id.to_string().into();
            for (k, text) in ep.instructions.iter().enumerate() {
                let instr_id = format!("{}_{k}", ep.id);
                ann.official.push(instr_id.clone());
                ann.duet.push(instr_id.clone());
                let ins = Instruction {
                    instr_id: instr_id.clone(),
                    scan: scan.clone(),
                    path: path.clone(),
                    text: text.as_str().into(),
                    obj_id: Some(obj_id.clone()),
                };
                ann.by_id.insert(instr_id, ins);
            }
        }
        ann.dedup_ids();
        ann
    }

    fn empty(task: Task) -> Self {
        Self { task, official: Vec::new(), duet: Vec::new(), by_id: FxHashMap::default() }
    }

    fn dedup_ids(&mut self) {
        for ids in [&mut self.official, &mut self.duet] {
            let mut seen = FxHashSet::default();
            let keep: Vec<bool> = ids.iter().map(|id| seen.insert(id.as_str())).collect();
            drop(seen);
            let mut keep = keep.into_iter();
            ids.retain(|_| keep.next().unwrap_or(true));
        }
    }

    /// Only the instructions `keep` accepts are expected and scored (e.g. the episodes an agent ran when it ran a
    /// subset of a split); ground truth stays readable for every id.
    pub fn retain_ids(&mut self, keep: impl Fn(&str) -> bool) {
        self.official.retain(|id| keep(id));
        self.duet.retain(|id| keep(id));
    }

    /// Load one or more `R2R_<split>.json` files.
    pub fn load_r2r(paths: &[&Path]) -> Result<Self> {
        let files = paths.iter().map(|path| read_file(path)).collect::<Result<Vec<_>>>()?;
        let mut episodes = Vec::new();
        for (path, bytes) in paths.iter().zip(&files) {
            episodes.append(&mut parse_r2r_borrowed(path, bytes)?);
        }
        Ok(Self::r2r_borrowed(&episodes))
    }

    fn r2r_borrowed(episodes: &[BorrowedR2rEpisode<'_>]) -> Self {
        Self::r2r_from(episodes.iter().map(|ep| (&*ep.scan, ep.path_id, &ep.path[..], &ep.instructions[..])))
    }

    /// Load one or more `REVERIE_<split>.json` files.
    pub fn load_reverie(paths: &[&Path]) -> Result<Self> {
        let mut episodes = Vec::new();
        for path in paths {
            let bytes = read_file(path)?;
            episodes.append(&mut parse_reverie(path, &bytes)?);
        }
        Ok(Self::reverie(&episodes))
    }

    /// Parse the bytes of one `R2R_<split>.json` (`path` names it in errors).
    pub fn r2r_from_json_bytes(path: &Path, bytes: &[u8]) -> Result<Self> {
        Ok(Self::r2r_borrowed(&parse_r2r_borrowed(path, bytes)?))
    }

    /// Parse the bytes of one `REVERIE_<split>.json` (`path` names it in errors).
    pub fn reverie_from_json_bytes(path: &Path, bytes: &[u8]) -> Result<Self> {
        Ok(Self::reverie(&parse_reverie(path, bytes)?))
    }

    /// The task of these annotations.
    pub fn task(&self) -> Task {
        self.task
    }

    /// Instruction ids the official evaluator expects.
    pub fn official_ids(&self) -> &[String] {
        &self.official
    }

    /// Instruction ids DUET can score.
    pub fn duet_ids(&self) -> &[String] {
        &self.duet
    }

    /// Ground truth of an instruction id.
    pub fn get(&self, instr_id: &str) -> Option<&Instruction> {
        self.by_id.get(instr_id)
    }

    /// Every scan the annotations use.
    pub fn scans(&self) -> Vec<String> {
        let mut scans: Vec<String> = self.by_id.values().map(|i| i.scan.to_string()).collect();
        scans.sort();
        scans.dedup();
        scans
    }
}

/// [`R2rEpisode`] with its strings borrowed from the file where they have no escapes: the same fields, so the same
/// files are accepted and refused with the same errors, with fewer copies of the instruction texts and ids.
#[derive(Deserialize)]
struct BorrowedR2rEpisode<'a> {
    #[serde(default)]
    #[allow(dead_code)]
    distance: Option<f64>,
    #[serde(borrow)]
    scan: Cow<'a, str>,
    path_id: u64,
    #[serde(borrow)]
    path: Vec<Text<'a>>,
    #[allow(dead_code)]
    heading: f64,
    #[serde(borrow)]
    instructions: Vec<Text<'a>>,
}

/// A string borrowed from the file when it has no escapes (serde borrows only a `Cow` field, not a `Vec`'s items).
#[derive(Deserialize)]
#[serde(transparent)]
struct Text<'a>(#[serde(borrow)] Cow<'a, str>);

impl AsRef<str> for Text<'_> {
    fn as_ref(&self) -> &str {
        &self.0
    }
}

fn parse_r2r_borrowed<'a>(path: &Path, bytes: &'a [u8]) -> Result<Vec<BorrowedR2rEpisode<'a>>> {
    let eps: Vec<BorrowedR2rEpisode<'a>> = parse_json(path, bytes)?;
    check_paths(path, eps.iter().map(|e| (e.path_id.to_string(), e.path.len())))?;
    Ok(eps)
}

fn parse_reverie(path: &Path, bytes: &[u8]) -> Result<Vec<ReverieEpisode>> {
    let eps: Vec<ReverieEpisode> = parse_json(path, bytes)?;
    check_paths(path, eps.iter().map(|e| (e.id.clone(), e.path.len())))?;
    Ok(eps)
}

/// Every episode needs a path: its first viewpoint is the start.
fn check_paths(path: &Path, episodes: impl Iterator<Item = (String, usize)>) -> Result<()> {
    for (id, len) in episodes {
        if len == 0 {
            return Err(EvalError::Format {
                path: path.to_owned(),
                message: format!("episode {id} has an empty path"),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retained_ids_are_the_only_ones_expected() {
        let json = br#"[{"scan": "s", "path_id": 7, "path": ["a", "b"], "heading": 0.0, "distance": 1.0,
                          "instructions": ["go", "walk", "move"]},
                         {"scan": "s", "path_id": 8, "path": ["b", "a"], "heading": 0.0, "distance": 1.0,
                          "instructions": ["back", "return", "again"]}]"#;
        let mut ann = Annotations::r2r_from_json_bytes(Path::new("<test>"), json).expect("annotations");
        assert_eq!(ann.official_ids().len(), 6);
        ann.retain_ids(|id| id.starts_with("8_") && id != "8_2");
        assert_eq!(ann.official_ids(), ["8_0", "8_1"]);
        assert_eq!(ann.duet_ids(), ["8_0", "8_1"]);
        assert!(ann.get("7_0").is_some(), "ground truth stays readable");
    }
}

//! Replays DUET's recorded rollouts (`shared/reference/duet-small*/scene.json`) through the memory and
//! compares every graph-side tensor with what DUET's own agent wrote to `episode.safetensors`,
//! `batch.safetensors` and `step.safetensors` (node order included).

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::SafeTensors;
use serde_json::Value;

use sali_graph::{
    Candidate, HostTensor, HybridMemory, MemoryConfig, Observation, PanoramaTokens, PolicyInputs, SampleInput,
    build_policy_inputs,
};

use crate::common::{RefTensor, f32s, i64s, shared_file, u8s};

/// The exactness bar of the issue.
const TOL: f32 = 1e-6;

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).expect("read scene.json");
    serde_json::from_str(&text).expect("parse scene.json")
}

fn position(scene: &Value, vp: &str) -> [f64; 3] {
    let p = scene["positions"][vp].as_array().unwrap_or_else(|| panic!("no position for {vp}"));
    [0, 1, 2].map(|i| p[i].as_f64().expect("coordinate"))
}

fn observation(scene: &Value, ob: &Value) -> Observation {
    let vp = ob["viewpoint"].as_str().expect("viewpoint");
    Observation {
        viewpoint: vp.to_owned(),
        position_in_world: position(scene, vp),
        heading: ob["heading"].as_f64().expect("heading"),
        elevation: ob["elevation"].as_f64().expect("elevation"),
        candidates: ob["candidates"]
            .as_array()
            .expect("candidates")
            .iter()
            .map(|c| {
                let id = c["viewpointId"].as_str().expect("viewpointId");
                Candidate { viewpoint_id: id.to_owned(), position_in_world: position(scene, id) }
            })
            .collect(),
    }
}

/// Max abs differences per tensor name, over everything compared.
#[derive(Default)]
struct Diffs(BTreeMap<String, f32>);

impl Diffs {
    fn note(&mut self, name: &str, diff: f32) {
        let e = self.0.entry(name.to_owned()).or_insert(0.0);
        *e = e.max(diff);
    }
}

fn compare_f32(
    diffs: &mut Diffs,
    name: &str,
    ours: &HostTensor<f32>,
    theirs: &RefTensor<f32>,
    row_mask: Option<&RefTensor<u8>>,
) {
    assert_eq!(ours.shape, theirs.shape, "{name}: shape");
    // With a row mask [B, L], rows whose mask is 0 are padding DUET leaves unspecified.
    let row_len = match row_mask {
        Some(m) => ours.data.len() / m.data.len(),
        None => 1,
    };
    let mut max = 0.0f32;
    for (k, (a, b)) in ours.data.iter().zip(&theirs.data).enumerate() {
        if row_mask.is_some_and(|m| m.data[k / row_len] == 0) {
            continue;
        }
        let d = (a - b).abs();
        assert!(d <= TOL, "{name}: flat index {k} ours {a} DUET {b} (|diff| {d})");
        max = max.max(d);
    }
    diffs.note(name, max);
}

fn compare_exact<T: PartialEq + std::fmt::Debug>(name: &str, ours: &HostTensor<T>, theirs: &RefTensor<T>) {
    assert_eq!(ours.shape, theirs.shape, "{name}: shape");
    assert_eq!(ours.data, theirs.data, "{name}: values");
}

fn meta_ids(meta: &Value, key: &str) -> Vec<Vec<Option<String>>> {
    serde_json::from_value(meta[key].clone()).unwrap_or_else(|e| panic!("metadata {key}: {e}"))
}

/// Compares the graph-side tensors of one step; `prefix` is `"t<k>."` or `""` (step file).
fn compare_step(
    diffs: &mut Diffs,
    st: &SafeTensors<'_>,
    meta: &Value,
    prefix: &str,
    ours: &PolicyInputs,
    has_objects: bool,
) {
    let n = |name: &str| format!("{prefix}{name}");
    assert_eq!(ours.gmap_vpids, meta_ids(meta, &n("gmap_vpids")), "{prefix}gmap_vpids");
    assert_eq!(ours.vp_cand_vpids, meta_ids(meta, &n("vp_cand_vpids")), "{prefix}vp_cand_vpids");
    let gmap_masks = u8s(st, &n("gmap_masks"));
    compare_exact("gmap_masks", &ours.gmap_masks, &gmap_masks);
    compare_exact("gmap_visited_masks", &ours.gmap_visited_masks, &u8s(st, &n("gmap_visited_masks")));
    compare_exact("gmap_step_ids", &ours.gmap_step_ids, &i64s(st, &n("gmap_step_ids")));
    compare_f32(diffs, "gmap_pos_fts", &ours.gmap_pos_fts, &f32s(st, &n("gmap_pos_fts")), None);
    compare_f32(diffs, "gmap_pair_dists", &ours.gmap_pair_dists, &f32s(st, &n("gmap_pair_dists")), None);
    compare_f32(diffs, "gmap_img_embeds", &ours.gmap_img_embeds, &f32s(st, &n("gmap_img_embeds")), None);
    let vp_masks = u8s(st, &n("vp_masks"));
    compare_exact("vp_masks", &ours.vp_masks, &vp_masks);
    compare_exact("vp_nav_masks", &ours.vp_nav_masks, &u8s(st, &n("vp_nav_masks")));
    if has_objects {
        compare_exact("vp_obj_masks", &ours.vp_obj_masks, &u8s(st, &n("vp_obj_masks")));
    }
    compare_f32(diffs, "vp_pos_fts", &ours.vp_pos_fts, &f32s(st, &n("vp_pos_fts")), None);
    compare_f32(diffs, "vp_img_embeds", &ours.vp_img_embeds, &f32s(st, &n("vp_img_embeds")), Some(&vp_masks));
    compare_exact("vp_cand_gmap_idx", &ours.vp_cand_gmap_idx, &i64s(st, &n("vp_cand_gmap_idx")));
    // With no imagination node, the imagination inputs are empty.
    assert_eq!(ours.imag_masks.shape[1], 0);
}

/// Replays `scene[key]` (`"episode"` or `"batch"`) of one reference folder.
fn replay(folder: &str, key: &str, diffs: &mut Diffs) -> Option<Vec<PolicyInputs>> {
    let scene_path = shared_file(&format!("reference/{folder}/scene.json"))?;
    let scene = read_json(&scene_path);
    let file = scene[key]["file"].as_str().expect("file");
    let st_path = shared_file(&format!("reference/{folder}/{file}"))?;
    let bytes = std::fs::read(&st_path).expect("read safetensors");
    let (_, header) = SafeTensors::read_metadata(&bytes).expect("safetensors header");
    let meta_text = header.metadata().as_ref().and_then(|m| m.get("json")).expect("json metadata entry").clone();
    let meta: Value = serde_json::from_str(&meta_text).expect("metadata json");
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    let has_objects = scene["dataset"] == "reverie";

    let episodes: Vec<usize> = serde_json::from_value(scene[key]["episodes"].clone()).expect("episode list");
    let steps = scene[key]["steps"].as_array().expect("steps");
    let batch = episodes.len();
    let obs_at = |t: usize, i: usize| observation(&scene, &steps[t]["obs"][i]);

    let mut memories: Vec<HybridMemory> = (0..batch)
        .map(|i| {
            let ob = obs_at(0, i);
            let mut m = HybridMemory::new(ob.viewpoint.clone(), MemoryConfig::default()).expect("memory");
            m.update_graph(&ob).expect("update_graph");
            m
        })
        .collect();
    let mut ended = vec![false; batch];
    let mut legs: Vec<Vec<Vec<String>>> = (0..batch).map(|i| vec![vec![obs_at(0, i).viewpoint]]).collect();
    let mut all_inputs = Vec::new();

    for t in 0..steps.len() {
        let prefix = format!("t{t}.");
        let pano = f32s(&st, &format!("{prefix}pano_embeds"));
        let view_lens = i64s(&st, &format!("{prefix}view_lens"));
        let obj_lens = has_objects.then(|| i64s(&st, &format!("{prefix}obj_lens")));
        let (lp, dim) = (pano.shape[1], pano.shape[2]);
        let obs: Vec<Observation> = (0..batch).map(|i| obs_at(t, i)).collect();
        let tokens: Vec<PanoramaTokens<'_>> = (0..batch)
            .map(|i| PanoramaTokens {
                embeds: &pano.data[i * lp * dim..(i + 1) * lp * dim],
                dim,
                view_lens: view_lens.data[i] as usize,
                obj_lens: obj_lens.as_ref().map_or(0, |o| o.data[i] as usize),
            })
            .collect();
        for i in 0..batch {
            if !ended[i] {
                memories[i].record_step(t, &obs[i], &tokens[i]).expect("record_step");
            }
        }
        let samples: Vec<SampleInput<'_>> = (0..batch)
            .map(|i| SampleInput { memory: &memories[i], observation: &obs[i], panorama: tokens[i] })
            .collect();
        let inputs = build_policy_inputs(&samples).expect("policy inputs");
        compare_step(diffs, &st, &meta, &prefix, &inputs, has_objects);

        // The agent's side of the step: stop probabilities, the teacher's move, the graph update.
        let probs = f32s(&st, &format!("{prefix}fused_probs"));
        let teacher: Vec<i64> =
            serde_json::from_value(meta[format!("{prefix}teacher_action")].clone()).expect("teacher");
        let lg = probs.shape[1];
        let mut just_ended = vec![false; batch];
        for i in 0..batch {
            if ended[i] {
                assert_eq!(teacher[i], -100, "an ended sample has no teacher action");
                continue;
            }
            let graph = memories[i].graph();
            let cur = graph.node(&obs[i].viewpoint).expect("current node");
            memories[i].record_stop_prob(cur, probs.data[i * lg]).expect("stop prob");
            let graph = memories[i].graph();
            if teacher[i] == 0 || inputs.no_vp_left[i] {
                just_ended[i] = true;
                let best = graph.best_stop_node().expect("a stop node");
                if best != cur {
                    legs[i].push(names(&memories[i], &graph.path(cur, best).expect("path")));
                }
            } else {
                let target = inputs.gmap_vpids[i][teacher[i] as usize].as_deref().expect("teacher target");
                let target = graph.node(target).expect("target node");
                legs[i].push(names(&memories[i], &graph.path(cur, target).expect("path")));
            }
        }
        if t + 1 < steps.len() {
            for i in 0..batch {
                if !ended[i] {
                    let next = obs_at(t + 1, i);
                    memories[i].update_graph(&next).expect("update_graph after move");
                }
            }
        }
        for i in 0..batch {
            ended[i] |= just_ended[i];
        }
        all_inputs.push(inputs);
    }

    // DUET's returned trajectories: each move appends FloydGraph's path to the target.
    let expected_legs: Vec<Vec<Vec<String>>> = scene[key]["trajectory"]
        .as_array()
        .expect("trajectory")
        .iter()
        .map(|tr| serde_json::from_value(tr["path"].clone()).expect("path"))
        .collect();
    assert_eq!(legs, expected_legs, "{folder} {key}: trajectories");
    Some(all_inputs)
}

fn names(memory: &HybridMemory, path: &[sali_graph::RealNodeId]) -> Vec<String> {
    path.iter().map(|&n| memory.graph().viewpoint(n).expect("node").to_owned()).collect()
}

fn report(label: &str, diffs: &Diffs) {
    for (name, d) in &diffs.0 {
        eprintln!("{label}: max |ours - DUET| {name} = {d:.3e}");
    }
}

#[test]
fn r2r_episode_matches_duet() {
    let mut diffs = Diffs::default();
    if replay("duet-small", "episode", &mut diffs).is_some() {
        report("duet-small episode", &diffs);
    }
}

#[test]
fn r2r_batch_matches_duet() {
    let mut diffs = Diffs::default();
    if replay("duet-small", "batch", &mut diffs).is_some() {
        report("duet-small batch", &diffs);
    }
}

#[test]
fn reverie_episode_matches_duet() {
    let mut diffs = Diffs::default();
    if replay("duet-small-reverie", "episode", &mut diffs).is_some() {
        report("duet-small-reverie episode", &diffs);
    }
}

#[test]
fn reverie_batch_matches_duet() {
    let mut diffs = Diffs::default();
    if replay("duet-small-reverie", "batch", &mut diffs).is_some() {
        report("duet-small-reverie batch", &diffs);
    }
}

/// `step.safetensors` is episode step `from_episode_step` without the `t<k>.` prefix.
#[test]
fn step_file_matches_duet() {
    for folder in ["duet-small", "duet-small-reverie"] {
        let mut diffs = Diffs::default();
        let Some(inputs) = replay(folder, "episode", &mut diffs) else {
            return;
        };
        let Some(scene_path) = shared_file(&format!("reference/{folder}/scene.json")) else {
            return;
        };
        let scene = read_json(&scene_path);
        let t = scene["step"]["from_episode_step"].as_u64().expect("step") as usize;
        let Some(path) = shared_file(&format!("reference/{folder}/step.safetensors")) else {
            return;
        };
        let bytes = std::fs::read(&path).expect("read step file");
        let (_, header) = SafeTensors::read_metadata(&bytes).expect("header");
        let meta: Value =
            serde_json::from_str(header.metadata().as_ref().and_then(|m| m.get("json")).expect("json metadata"))
                .expect("metadata json");
        let st = SafeTensors::deserialize(&bytes).expect("safetensors");
        let mut step_diffs = Diffs::default();
        compare_step(&mut step_diffs, &st, &meta, "", &inputs[t], scene["dataset"] == "reverie");
        report(&format!("{folder} step"), &step_diffs);
    }
}

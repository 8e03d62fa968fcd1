//! Replays DUET's recorded rollouts (`shared/reference/duet-small*/scene.json`) through the memory and
//! compares every graph-side tensor with what DUET's own agent wrote to `episode.safetensors`,
//! `batch.safetensors` and `step.safetensors` (node order included).

use std::collections::BTreeMap;

use safetensors::SafeTensors;
use serde_json::Value;

use sali_graph::{
    DuetScene, GraphError, HostTensor, MemoryConfig, Observation, PolicyInputs, RolloutKind, RolloutModel,
    StepPanorama, teacher_forced_rollout,
};

use crate::common::{RefTensor, f32s, i64s, shared_file, u8s};

/// The exactness bar of the issue.
const TOL: f32 = 1e-6;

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

/// Feeds the rollout driver DUET's recorded panorama embeddings and fused probabilities.
struct Recorded<'a> {
    st: &'a SafeTensors<'a>,
    has_objects: bool,
}

impl RolloutModel for Recorded<'_> {
    type Error = GraphError;

    fn panorama(&mut self, t: usize, _: &[Observation]) -> Result<StepPanorama, GraphError> {
        let pano = f32s(self.st, &format!("t{t}.pano_embeds"));
        let lens = |name: &str| i64s(self.st, &format!("t{t}.{name}")).data.iter().map(|&n| n as usize).collect();
        let view_lens: Vec<usize> = lens("view_lens");
        let obj_lens = if self.has_objects { lens("obj_lens") } else { vec![0; view_lens.len()] };
        Ok(StepPanorama { embeds: HostTensor { shape: pano.shape, data: pano.data }, view_lens, obj_lens })
    }

    fn fused_probs(&mut self, t: usize, _: &PolicyInputs) -> Result<HostTensor<f32>, GraphError> {
        let probs = f32s(self.st, &format!("t{t}.fused_probs"));
        Ok(HostTensor { shape: probs.shape, data: probs.data })
    }
}

/// The bytes of a recorded tensor file and its `json` metadata.
fn tensor_file(folder: &str, file: &str) -> Option<(Vec<u8>, Value)> {
    let st_path = shared_file(&format!("reference/{folder}/{file}"))?;
    let bytes = std::fs::read(&st_path).expect("read safetensors");
    let (_, header) = SafeTensors::read_metadata(&bytes).expect("safetensors header");
    let meta_text = header.metadata().as_ref().and_then(|m| m.get("json")).expect("json metadata entry").clone();
    let meta: Value = serde_json::from_str(&meta_text).expect("metadata json");
    Some((bytes, meta))
}

fn scene(folder: &str) -> Option<DuetScene> {
    let scene_path = shared_file(&format!("reference/{folder}/scene.json"))?;
    let text = std::fs::read_to_string(&scene_path).expect("read scene.json");
    Some(DuetScene::from_json(&text).expect("parse scene.json"))
}

/// Replays the `kind` rollout of one reference folder with `sali_graph::duet_scene`.
fn replay(folder: &str, kind: RolloutKind, diffs: &mut Diffs) -> Option<Vec<PolicyInputs>> {
    let scene = scene(folder)?;
    let rollout = scene.rollout(kind);
    let (bytes, meta) = tensor_file(folder, &rollout.file)?;
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    let has_objects = scene.has_objects();

    let mut model = Recorded { st: &st, has_objects };
    let record = teacher_forced_rollout(rollout, MemoryConfig::default(), &mut model).expect("rollout");
    assert_eq!(record.inputs.len(), rollout.steps.len());
    for (t, (inputs, step)) in record.inputs.iter().zip(&rollout.steps).enumerate() {
        let prefix = format!("t{t}.");
        compare_step(diffs, &st, &meta, &prefix, inputs, has_objects);
        // scene.json and the tensor file's metadata record the same teacher and node orders.
        let teacher: Vec<i64> =
            serde_json::from_value(meta[format!("{prefix}teacher_action")].clone()).expect("teacher");
        assert_eq!(step.teacher_actions, teacher, "{folder} {prefix}teacher_action");
        assert_eq!(inputs.gmap_vpids, step.gmap_vpids, "{folder} {prefix}gmap_vpids (scene)");
        assert_eq!(inputs.vp_cand_vpids, step.vp_cand_vpids, "{folder} {prefix}vp_cand_vpids (scene)");
    }

    // DUET's returned trajectories: each move appends FloydGraph's path to the target.
    let expected_legs: Vec<Vec<Vec<String>>> = rollout.trajectories.iter().map(|tr| tr.path.clone()).collect();
    assert_eq!(record.trajectories, expected_legs, "{folder} {}: trajectories", kind.key());
    // The recorded stop probabilities are DUET's `details` (the same f32, through f64 and back).
    let expected_stops: Vec<_> = rollout.trajectories.iter().map(|tr| tr.stop_probs.clone()).collect();
    assert_eq!(record.stop_probs, expected_stops, "{folder} {}: stop probabilities", kind.key());
    Some(record.inputs)
}

fn report(label: &str, diffs: &Diffs) {
    for (name, d) in &diffs.0 {
        eprintln!("{label}: max |ours - DUET| {name} = {d:.3e}");
    }
}

#[test]
fn r2r_episode_matches_duet() {
    let mut diffs = Diffs::default();
    if replay("duet-small", RolloutKind::Episode, &mut diffs).is_some() {
        report("duet-small episode", &diffs);
    }
}

#[test]
fn r2r_batch_matches_duet() {
    let mut diffs = Diffs::default();
    if replay("duet-small", RolloutKind::Batch, &mut diffs).is_some() {
        report("duet-small batch", &diffs);
    }
}

#[test]
fn reverie_episode_matches_duet() {
    let mut diffs = Diffs::default();
    if replay("duet-small-reverie", RolloutKind::Episode, &mut diffs).is_some() {
        report("duet-small-reverie episode", &diffs);
    }
}

#[test]
fn reverie_batch_matches_duet() {
    let mut diffs = Diffs::default();
    if replay("duet-small-reverie", RolloutKind::Batch, &mut diffs).is_some() {
        report("duet-small-reverie batch", &diffs);
    }
}

/// `step.safetensors` is episode step `from_episode_step` without the `t<k>.` prefix.
#[test]
fn step_file_matches_duet() {
    for folder in ["duet-small", "duet-small-reverie"] {
        let mut diffs = Diffs::default();
        // A missing folder skips that folder only.
        let Some(inputs) = replay(folder, RolloutKind::Episode, &mut diffs) else {
            continue;
        };
        let Some(scene) = scene(folder) else {
            continue;
        };
        let (file, t) = scene.step.clone().expect("scene.step");
        let Some((bytes, meta)) = tensor_file(folder, &file) else {
            continue;
        };
        let st = SafeTensors::deserialize(&bytes).expect("safetensors");
        let mut step_diffs = Diffs::default();
        compare_step(&mut step_diffs, &st, &meta, "", &inputs[t], scene.has_objects());
        report(&format!("{folder} step"), &step_diffs);
    }
}

/// A teacher action that does not lead where the scene's next observation is: the driver names the
/// contradiction instead of silently replaying a different rollout.
#[test]
fn wrong_teacher_action_is_a_typed_error() {
    let Some(scene) = scene("duet-small") else {
        return;
    };
    let Some((bytes, _)) = tensor_file("duet-small", &scene.episode.file) else {
        return;
    };
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    let mut rollout = scene.episode.clone();
    // Step 0 at A: gmap [stop, A, B, D1]; the teacher goes to B (2). Send it to D1 instead.
    assert_eq!(rollout.steps[0].teacher_actions, vec![2]);
    rollout.steps[0].teacher_actions[0] = 3;
    let err = teacher_forced_rollout(&rollout, MemoryConfig::default(), &mut Recorded { st: &st, has_objects: false })
        .expect_err("a wrong teacher action must fail");
    assert_eq!(
        err,
        GraphError::Scene {
            item: "episode.steps[1].obs[0].viewpoint".into(),
            reason: "`B`, but the teacher moved the agent to `D1`".into()
        }
    );
    // An index past the map, and an action for an ended sample.
    rollout.steps[0].teacher_actions[0] = 9;
    let err = teacher_forced_rollout(&rollout, MemoryConfig::default(), &mut Recorded { st: &st, has_objects: false })
        .expect_err("an index past the map must fail");
    assert!(matches!(&err, GraphError::Scene { item, .. } if item == "episode.steps[0].teacher_action[0]"), "{err}");
    let mut rollout = scene.batch.clone();
    rollout.steps[2].teacher_actions[1] = 0;
    let Some((bytes, _)) = tensor_file("duet-small", &rollout.file) else {
        return;
    };
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    let err = teacher_forced_rollout(&rollout, MemoryConfig::default(), &mut Recorded { st: &st, has_objects: false })
        .expect_err("an action for an ended sample must fail");
    assert!(matches!(&err, GraphError::Scene { item, .. } if item == "batch.steps[2].teacher_action[1]"), "{err}");
}

/// Malformed scene files: a typed error naming the JSON item, never a panic.
#[test]
fn malformed_scene_names_the_item() {
    let item_of = |text: &str| match DuetScene::from_json(text) {
        Err(GraphError::Scene { item, .. }) => item,
        other => panic!("expected a scene error, got {other:?}"),
    };
    assert_eq!(item_of("not json"), "scene.json");
    assert_eq!(item_of("{}"), "dataset");
    let Some(path) = shared_file("reference/duet-small/scene.json") else {
        return;
    };
    let good: Value = serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json");
    assert!(DuetScene::from_json(&good.to_string()).is_ok());
    let broken = |edit: &dyn Fn(&mut Value)| {
        let mut v = good.clone();
        edit(&mut v);
        item_of(&v.to_string())
    };
    assert_eq!(
        broken(&|v| v["episode"]["steps"][1]["obs"][0]["heading"] = "east".into()),
        "episode.steps[1].obs[0].heading"
    );
    assert_eq!(
        broken(&|v| v["batch"]["steps"][0]["obs"][1]["candidates"][0]["viewpointId"] = "nowhere".into()),
        "positions.nowhere"
    );
    assert_eq!(
        broken(&|v| v["episode"]["steps"][2]["teacher_action"] = serde_json::json!([0, 1])),
        "episode.steps[2].teacher_action"
    );
    assert_eq!(broken(&|v| v["positions"]["A"] = serde_json::json!([0.0, 1.0])), "positions.A");
    assert_eq!(broken(&|v| v["step"]["from_episode_step"] = 7.into()), "step.from_episode_step");
    assert_eq!(broken(&|v| v["batch"]["trajectory"] = serde_json::json!([])), "batch.trajectory");
}

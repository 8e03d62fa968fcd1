//! A DUET checkpoint on real scans with DUET's own feature files, against DUET's own agent
//! (`../shared/reference/duet-real-scans/`, its README): trajectories, `predObjId`, and every recorded step
//! (camera, candidates, map order, decisions, logits to 1e-5), with leniency only at and after the step that made
//! an episode `near_tie`.

use std::collections::HashMap;
use std::path::PathBuf;

use sali_agent::{
    DuetRun, DuetRunConfig, EncodedEpisode, Hdf5FeatureConfig, Hdf5Features, MatterSimScans, TaskKind, duet_env_order,
    duet_submission_json, load_duet_model, load_encoded_episodes, run_duet,
};
use serde_json::Value;

struct Inputs {
    dir: PathBuf,
    connectivity: PathBuf,
    checkpoint: PathBuf,
    config: PathBuf,
}

fn inputs(task: TaskKind) -> Option<Inputs> {
    let dir = sali_testkit::shared("reference/duet-real-scans")?;
    let connectivity = sali_testkit::shared("data/matterport/connectivity")?;
    let (checkpoint, config) = match task {
        // R2R goes through DUET's own `.pt` (converted in memory); REVERIE through safetensors.
        TaskKind::R2r => (
            sali_testkit::shared("reference/duet-small/checkpoint.pt")?,
            sali_testkit::shared("reference/duet-small/config.json")?,
        ),
        TaskKind::Reverie => (
            sali_testkit::shared("reference/duet-small-reverie/weights.safetensors")?,
            sali_testkit::shared("reference/duet-small-reverie/config.json")?,
        ),
    };
    Some(Inputs { dir, connectivity, checkpoint, config })
}

fn load(path: PathBuf) -> Value {
    serde_json::from_str(&std::fs::read_to_string(&path).expect("read")).expect("json")
}

thread_local! {
    /// The largest fused-logit difference from DUET's seen by this thread's comparisons (reported).
    static MAX_DIFF: std::cell::Cell<f64> = const { std::cell::Cell::new(0.0) };
}

/// The reference's `margin` below this flags the step (README: `near_tie_threshold`).
const NEAR_TIE: f64 = 1e-4;

/// Runs the task with episodes in `order` (instr ids; repeats allowed, as DUET's padded last batch) and returns
/// the run and the index of each id's first occurrence.
fn run(task: TaskKind, inp: &Inputs, order: Vec<String>) -> (DuetRun, HashMap<String, usize>) {
    let model = load_duet_model(&inp.checkpoint, Some(&inp.config)).expect("model");
    let cfg = model.config().clone();
    let (ann, objects) = match task {
        TaskKind::R2r => ("R2R_val_unseen_enc.json", None),
        TaskKind::Reverie => {
            ("REVERIE_val_unseen_enc.json", Some(inp.dir.join("obj.avg.top3.min80_vit_base_patch16_224_imagenet.hdf5")))
        }
    };
    let features = Hdf5Features::open(Hdf5FeatureConfig {
        views: inp.dir.join("pth_vit_base_patch16_224_imagenet.hdf5"),
        objects,
        image_feat_size: cfg.image_feat_size,
        obj_feat_size: cfg.obj_feat_size,
        max_objects: None,
    })
    .expect("features");
    let all = load_encoded_episodes(&inp.dir.join(ann), task).expect("episodes");
    let by_id: HashMap<&str, &EncodedEpisode> = all.iter().map(|e| (e.episode.instr_id.as_str(), e)).collect();
    let episodes: Vec<EncodedEpisode> = order.iter().map(|id| (*by_id.get(id.as_str()).expect("id")).clone()).collect();
    let scans: Vec<String> = episodes.iter().map(|e| e.episode.scan.clone()).collect();
    let scans = MatterSimScans::load(&inp.connectivity, &scans).expect("scans");
    let out = run_duet(&model, &features, &scans, &episodes, DuetRunConfig::default(), &mut |_| {}).expect("run");
    let mut first = HashMap::new();
    for (k, r) in out.results.iter().enumerate() {
        first.entry(r.instr_id.clone()).or_insert(k);
    }
    (out, first)
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Compares every episode with DUET's record; returns (identical trajectories, near-tie episodes that diverged
/// only at or after their flagged step).
fn compare(
    task: TaskKind,
    out: &DuetRun,
    first: &HashMap<String, usize>,
    steps: &Value,
    check_cache: bool,
) -> (usize, usize) {
    let (mut same, mut lenient) = (0, 0);
    for ep in steps["episodes"].as_array().expect("episodes") {
        let id = ep["instr_id"].as_str().expect("id");
        let k = *first.get(id).unwrap_or_else(|| panic!("{id} was not run"));
        let (ours, seen) = (&out.results[k].record, &out.observed[k]);
        // The first step whose top-2 margin is under the threshold: decisions may differ from there on.
        let flagged = ep["steps"]
            .as_array()
            .expect("steps")
            .iter()
            .position(|s| s["margin"].as_f64().is_some_and(|m| m < NEAR_TIE));
        assert_eq!(ep["near_tie"].as_bool(), Some(flagged.is_some()), "{id}: near_tie flag vs step margins");
        let mut diverged = false;
        for (t, s) in ep["steps"].as_array().expect("steps").iter().enumerate() {
            if diverged {
                break;
            }
            let what = format!("{id} step {t}");
            let Some(step) = ours.steps.get(t) else { panic!("{what}: we ended earlier") };
            let o = &seen[t];
            assert_eq!(step.viewpoint, s["viewpoint"].as_str().expect("vp"), "{what}: viewpoint");
            assert_eq!(o.view_index as u64, s["viewIndex"].as_u64().expect("view"), "{what}: viewIndex");
            assert_eq!(o.heading, f(&s["heading"]), "{what}: heading");
            assert_eq!(o.elevation, f(&s["elevation"]), "{what}: elevation");
            let cands: Vec<&str> =
                s["cand_vpids"].as_array().expect("c").iter().map(|v| v.as_str().expect("c")).collect();
            assert_eq!(step.candidates, cands, "{what}: candidates");
            let points: Vec<usize> =
                s["cand_pointIds"].as_array().expect("p").iter().map(|v| v.as_u64().expect("p") as usize).collect();
            assert_eq!(o.point_ids, points, "{what}: pointIds");
            if check_cache {
                assert_eq!(Some(o.cached), s["cand_cached"].as_bool(), "{what}: cand_cached");
            }
            let gmap: Vec<Option<String>> =
                s["gmap_vpids"].as_array().expect("g").iter().map(|v| v.as_str().map(str::to_owned)).collect();
            assert_eq!(step.gmap_vpids, gmap, "{what}: gmap_vpids");
            let logits = s["fused_logits"].as_array().expect("logits");
            assert_eq!(step.fused_logits.len(), logits.len(), "{what}: logits");
            for (a, b) in step.fused_logits.iter().zip(logits) {
                match b.as_f64() {
                    None => assert_eq!(*a, f32::NEG_INFINITY, "{what}: a masked slot"),
                    Some(b) => {
                        let d = (f64::from(*a) - b).abs();
                        MAX_DIFF.with(|m| m.set(m.get().max(d)));
                        assert!(d < 1e-5, "{what}: logit {a} vs {b}");
                    }
                }
            }
            assert!((f64::from(step.stop_prob) - f(&s["stop_prob"])).abs() < 1e-5, "{what}: stop_prob");
            if step.action as u64 != s["action"].as_u64().expect("action") {
                assert_eq!(flagged, Some(t), "{what}: action {} vs DUET's {}", step.action, s["action"]);
                diverged = true;
                continue;
            }
            if task == TaskKind::Reverie {
                assert_eq!(step.object.as_deref(), s["og"].as_str(), "{what}: og");
            }
        }
        let traj: Vec<Vec<String>> = serde_json::from_value(ep["trajectory"].clone()).expect("trajectory");
        if ours.legs == traj {
            same += 1;
            assert_eq!(ours.stop_probs.len(), ep["stop_scores"].as_array().expect("scores").len(), "{id}: visited");
            if task == TaskKind::Reverie {
                assert_eq!(ours.pred_obj_id.as_deref(), ep["pred_objid"].as_str(), "{id}: pred_objid");
            }
        } else {
            assert!(flagged.is_some() && diverged, "{id}: trajectory differs from DUET's without a near tie");
            lenient += 1;
        }
    }
    (same, lenient)
}

fn duet_order(steps: &Value) -> Vec<String> {
    steps["batches"]
        .as_array()
        .expect("batches")
        .iter()
        .flat_map(|b| b["instr_ids"].as_array().expect("ids").iter().map(|v| v.as_str().expect("id").to_owned()))
        .collect()
}

#[test]
fn r2r_walks_like_duet() {
    let Some(inp) = inputs(TaskKind::R2r) else { return };
    let steps = load(inp.dir.join("r2r_steps.json"));
    // DUET's own batches (the padded last one included), so its candidate buffer fills in the same order.
    let (out, first) = run(TaskKind::R2r, &inp, duet_order(&steps));
    let (same, lenient) = compare(TaskKind::R2r, &out, &first, &steps, true);
    eprintln!(
        "R2R: {same} of 42 trajectories identical to DUET's, {lenient} differ after a flagged near tie; \
         max |fused logit - DUET's| {:.2e}",
        MAX_DIFF.with(std::cell::Cell::get)
    );
    assert_eq!(same + lenient, 42);
    assert!(same >= 40, "{same} identical trajectories of 42");
    // Annotation order: the same decisions (the buffer's history only moves bits).
    let (out, first) = run(TaskKind::R2r, &inp, annotation_order(TaskKind::R2r, &inp));
    assert_eq!(compare(TaskKind::R2r, &out, &first, &steps, false), (same, lenient));
    same_submission(TaskKind::R2r, &inp, &steps, "r2r_submit_val_unseen.json");
}

fn annotation_order(task: TaskKind, inp: &Inputs) -> Vec<String> {
    let file = match task {
        TaskKind::R2r => "R2R_val_unseen_enc.json",
        TaskKind::Reverie => "REVERIE_val_unseen_enc.json",
    };
    load_encoded_episodes(&inp.dir.join(file), task)
        .expect("episodes")
        .into_iter()
        .map(|e| e.episode.instr_id)
        .collect()
}

/// As `cargo xtask eval` runs it (DUET's env order, batches of 8, no padding): DUET's order and DUET's bytes.
fn same_submission(task: TaskKind, inp: &Inputs, steps: &Value, file: &str) {
    let mut order = annotation_order(task, inp);
    let mut encoded: Vec<EncodedEpisode> = order
        .iter()
        .map(|id| EncodedEpisode {
            episode: sali_agent::Episode {
                instr_id: id.clone(),
                scan: String::new(),
                start: String::new(),
                heading: 0.0,
                instruction: String::new(),
                path: Vec::new(),
                obj_id: None,
            },
            encoding: Vec::new(),
        })
        .collect();
    duet_env_order(&mut encoded, 0);
    order = encoded.into_iter().map(|e| e.episode.instr_id).collect();
    let env: Vec<String> = serde_json::from_value(steps["meta"]["env_data_order"].clone()).expect("order");
    assert_eq!(order, env, "Python's random.seed(0); random.shuffle");
    let (out, _) = run(task, inp, order);
    let ours = duet_submission_json(&out.results, task).expect("json");
    let theirs = std::fs::read_to_string(inp.dir.join(file)).expect("submission");
    assert!(ours == theirs, "{file}: the submission differs from DUET's bytes");
}

#[test]
fn reverie_walks_and_grounds_like_duet() {
    let Some(inp) = inputs(TaskKind::Reverie) else { return };
    let steps = load(inp.dir.join("reverie_steps.json"));
    let (out, first) = run(TaskKind::Reverie, &inp, duet_order(&steps));
    let (same, lenient) = compare(TaskKind::Reverie, &out, &first, &steps, true);
    eprintln!(
        "REVERIE: {same} of 20 trajectories and predObjIds identical to DUET's, {lenient} differ after a near tie; \
         max |fused logit - DUET's| {:.2e}",
        MAX_DIFF.with(std::cell::Cell::get)
    );
    assert_eq!(same + lenient, 20);
    assert!(same >= 19, "{same} identical trajectories of 20");
    same_submission(TaskKind::Reverie, &inp, &steps, "reverie_submit_val_unseen_dynamic.json");
}

//! `sali-env`'s MatterSim rule against what the Matterport3D Simulator and DUET returned on 10 real scans
//! (`../shared/reference/mattersim/`, its README): every record, every field, bit for bit (f32 fields compared as
//! the exact doubles the reference holds).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use sali_env::{DuetCandidate, MatterSimCamera, MatterSimScan, MatterSimState, NavigableLocation};
use serde_json::Value;

fn reference() -> Option<(PathBuf, PathBuf)> {
    let dir = sali_testkit::shared("reference/mattersim")?;
    let conn = sali_testkit::shared("data/matterport/connectivity")?;
    Some((dir, conn))
}

fn load(dir: &Path, name: &str) -> Value {
    let text = std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Scans loaded once per test.
struct Scans {
    dir: PathBuf,
    scans: HashMap<String, MatterSimScan>,
}

impl Scans {
    fn get(&mut self, scan: &str) -> &MatterSimScan {
        let dir = self.dir.clone();
        self.scans.entry(scan.into()).or_insert_with(|| MatterSimScan::load(&dir, scan).expect("scan"))
    }
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn u(v: &Value) -> usize {
    v.as_u64().unwrap_or_else(|| panic!("not an integer: {v}")) as usize
}

fn s(v: &Value) -> &str {
    v.as_str().unwrap_or_else(|| panic!("not a string: {v}"))
}

/// A navigable row as the reference writes it (`nav_fields`).
fn row(scan: &MatterSimScan, n: &NavigableLocation) -> Value {
    let p = n.position_in_world;
    serde_json::json!([
        scan.id(n.ix),
        n.ix,
        f64::from(n.rel_heading),
        n.rel_elevation,
        f64::from(n.rel_distance),
        f64::from(p[0]),
        f64::from(p[1]),
        f64::from(p[2])
    ])
}

fn rows(scan: &MatterSimScan, list: &[NavigableLocation]) -> Value {
    Value::Array(list.iter().map(|n| row(scan, n)).collect())
}

fn position(p: [f32; 3]) -> Value {
    serde_json::json!([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
}

/// DUET's fresh dict, keys in DUET's order (`feature` dropped, as in the reference).
fn fresh_json(scan: &MatterSimScan, c: &DuetCandidate) -> Value {
    serde_json::json!({
        "heading": c.heading, "elevation": c.elevation,
        "normalized_heading": c.normalized_heading, "normalized_elevation": c.normalized_elevation,
        "scanId": scan.scan(), "viewpointId": scan.id(c.ix), "pointId": c.point_id,
        "distance": c.distance, "idx": c.idx, "position": position(c.position_in_world),
    })
}

fn cached_json(scan: &MatterSimScan, c: &DuetCandidate, view_index: usize) -> Value {
    let c = c.cached(view_index);
    serde_json::json!({
        "scanId": scan.scan(), "viewpointId": scan.id(c.ix), "pointId": c.point_id, "idx": c.idx,
        "position": position(c.position_in_world), "heading": c.heading, "elevation": c.elevation,
    })
}

fn camera_matches(cam: &MatterSimCamera, rec: &Value) -> bool {
    cam.heading == f(&rec["heading"]) && cam.elevation == f(&rec["elevation"]) && cam.view_index == u(&rec["viewIndex"])
}

#[test]
fn every_candidate_record_is_reproduced_bit_for_bit() {
    let Some((dir, conn)) = reference() else { return };
    let data = load(&dir, "candidates.json");
    let mut scans = Scans { dir: conn, scans: HashMap::new() };
    let samples = data["samples"].as_array().expect("samples");
    assert_eq!(samples.len(), 200);
    let (mut n_fresh, mut n_cached_differs) = (0, 0);
    for sample in samples {
        let scan = scans.get(s(&sample["scanId"]));
        let vp = s(&sample["viewpointId"]);
        let what = format!("{}/{vp} heading {}", scan.scan(), sample["heading_in"]);
        let state = MatterSimState::new_episode(scan, vp, f(&sample["heading_in"]), f(&sample["elevation_in"]))
            .expect("newEpisode");
        let st = &sample["state"];
        assert!(camera_matches(&state.camera, st), "{what}: start state {:?} vs {st}", state.camera);
        assert_eq!(position(scan.position_in_world(state.ix)), st["position"], "{what}: position");
        assert_eq!(rows(scan, &state.navigable), st["navigableLocations"], "{what}: navigableLocations");

        let fresh = scan.duet_candidates(state.ix, state.camera.view_index);
        let got: Vec<Value> = fresh.iter().map(|c| fresh_json(scan, c)).collect();
        assert_eq!(Value::Array(got), sample["candidate"], "{what}: fresh candidates");
        let cached: Vec<Value> = fresh.iter().map(|c| cached_json(scan, c, state.camera.view_index)).collect();
        assert_eq!(Value::Array(cached), sample["candidate_cached"], "{what}: cached candidates");
        n_fresh += fresh.len();
        n_cached_differs += fresh.iter().filter(|c| c.cached(state.camera.view_index).heading != c.heading).count();
    }
    // The README's counts: the cache's other rounding shows in 9 of the 741 candidates.
    assert_eq!((n_fresh, n_cached_differs), (741, 9));
}

#[test]
fn every_raw_state_and_random_run_is_reproduced() {
    let Some((dir, conn)) = reference() else { return };
    let data = load(&dir, "raw_states.json");
    let mut scans = Scans { dir: conn, scans: HashMap::new() };
    let mut n_records = 0;
    for vp in data["viewpoints"].as_array().expect("viewpoints") {
        let scan = scans.get(s(&vp["scanId"]));
        for rec in vp["sweep"].as_array().expect("sweep").iter().chain(vp["random_run"].as_array().expect("run")) {
            let ix = scan.index_of(s(&rec["viewpointId"])).expect("viewpoint");
            let list = scan.navigable(ix, f(&rec["heading"]), f(&rec["elevation"]));
            assert_eq!(rows(scan, &list), rec["navigableLocations"], "{}/{} step {}", scan.scan(), ix, rec["step"]);
            n_records += 1;
        }
        // Replay: the sweep from its newEpisode, then the random run's makeActions from its own start.
        for seq in ["sweep", "random_run"] {
            let run = vp[seq].as_array().expect("run");
            let a = &run[0]["action"];
            assert_eq!(s(&a[0]), "newEpisode");
            let mut state =
                MatterSimState::new_episode(scan, s(&vp["viewpointId"]), f(&a[1]), f(&a[2])).expect("newEpisode");
            for rec in run {
                let a = &rec["action"];
                if s(&a[0]) == "makeAction" {
                    state.make_action(scan, u(&a[1]), f(&a[2]), f(&a[3])).expect("makeAction");
                }
                let what = format!("{}/{} {seq} step {}", scan.scan(), s(&vp["viewpointId"]), rec["step"]);
                assert_eq!(scan.id(state.ix), s(&rec["viewpointId"]), "{what}: viewpoint");
                assert!(camera_matches(&state.camera, rec), "{what}: camera {:?}", state.camera);
                assert_eq!(rows(scan, &state.navigable), rec["navigableLocations"], "{what}: list");
                assert_eq!(row(scan, &state.navigable[0]), rec["location"], "{what}: location");
            }
        }
    }
    assert_eq!(n_records, 1220);
}

#[test]
fn duet_teleports_and_makeaction_walks_follow_every_trajectory() {
    let Some((dir, conn)) = reference() else { return };
    let data = load(&dir, "trajectories.json");
    let mut scans = Scans { dir: conn, scans: HashMap::new() };
    let trajectories = data["trajectories"].as_array().expect("trajectories");
    assert_eq!(trajectories.len(), 20);
    let structure = |scan: &MatterSimScan, list: &[DuetCandidate]| -> Value {
        list.iter().map(|c| serde_json::json!([scan.id(c.ix), c.point_id, c.idx])).collect()
    };
    for tr in trajectories {
        let scan = scans.get(s(&tr["scanId"]));
        let what = format!("{} path {}", scan.scan(), tr["path_id"]);
        // DUET: newEpisode at the annotated heading, then a teleport per move to the teacher's view.
        let steps = tr["duet"].as_array().expect("duet");
        let mut state =
            MatterSimState::new_episode(scan, s(&steps[0]["viewpoint"]), f(&tr["heading"]), 0.0).expect("newEpisode");
        for (t, st) in steps.iter().enumerate() {
            assert_eq!(scan.id(state.ix), s(&st["viewpoint"]), "{what} step {t}");
            assert!(camera_matches(&state.camera, st), "{what} step {t}: camera {:?}", state.camera);
            assert_eq!(position(scan.position_in_world(state.ix)), st["position"], "{what} step {t}");
            let cands = scan.duet_candidates(state.ix, state.camera.view_index);
            assert_eq!(structure(scan, &cands), st["candidate"], "{what} step {t}: candidates");
            if let Some(teacher) = st.get("teacher") {
                let chosen = &cands[u(&teacher["cand_pos"])];
                assert_eq!(scan.id(chosen.ix), s(&teacher["viewpointId"]));
                assert_eq!(chosen.point_id, u(&teacher["pointId"]));
                let camera = MatterSimCamera::duet_view(chosen.point_id).expect("view");
                state = MatterSimState {
                    ix: chosen.ix,
                    camera,
                    navigable: scan.navigable(chosen.ix, camera.heading, camera.elevation),
                };
            }
        }
        // The equivalent-action walk with makeAction.
        let walk = &tr["makeaction"];
        let obs = walk["obs"].as_array().expect("obs");
        let mut state =
            MatterSimState::new_episode(scan, s(&obs[0]["viewpoint"]), f(&tr["heading"]), 0.0).expect("newEpisode");
        let mut k = 0;
        for act in walk["actions"].as_array().expect("actions") {
            let args = act["args"].as_array().expect("args");
            state.make_action(scan, u(&args[0]), f(&args[1]), f(&args[2])).expect("makeAction");
            assert_eq!(scan.id(state.ix), s(&act["viewpointId"]), "{what}: {act}");
            assert!(camera_matches(&state.camera, act), "{what}: {act}");
            assert_eq!(state.navigable.len(), u(&act["n_navigable"]), "{what}: {act}");
            if s(&act["action"]) == "move" {
                k += 1;
                let o = &obs[k];
                assert!(camera_matches(&state.camera, o), "{what}: obs {k}");
                let cands = scan.duet_candidates(state.ix, state.camera.view_index);
                assert_eq!(structure(scan, &cands), o["candidate"], "{what}: obs {k}");
            }
        }
        assert_eq!(k + 1, obs.len(), "{what}: moves");
        assert_eq!(scan.id(state.ix), s(tr["path"].as_array().expect("path").last().expect("goal")));
    }
}

#[test]
fn bad_connectivity_is_a_typed_error() {
    let Some((_, conn)) = reference() else { return };
    assert!(matches!(MatterSimScan::load(&conn, "NoSuchScan"), Err(sali_env::EnvError::UnknownScan { .. })));
    let mut records = sali_eval::connectivity::read_records(&conn.join("EU6Fwq7SyZv_connectivity.json")).expect("read");
    let scan = MatterSimScan::from_records("EU6Fwq7SyZv", &records).expect("scan");
    assert!(matches!(scan.index_of("nope"), Err(sali_env::EnvError::UnknownViewpoint { .. })));
    records[3].unobstructed.pop();
    let err = MatterSimScan::from_records("EU6Fwq7SyZv", &records).expect_err("short row");
    assert!(err.to_string().contains(&records[3].image_id), "{err}");
}

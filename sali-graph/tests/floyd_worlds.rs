//! DUET's own `GraphMap` on three seeded 40-node worlds (`tests/fixtures/duet_floyd.json`, written
//! by `tests/fixtures/duet_floyd.py`): larger maps than the reference scene, including FloydGraph
//! distances longer than the true shortest path, reproduced to 1e-6 with node order.

use serde_json::Value;

use sali_graph::{
    Candidate, HostTensor, HybridMemory, MemoryConfig, Observation, PanoramaTokens, SampleInput, build_policy_inputs,
};

fn floats(v: &Value) -> Vec<f32> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number") as f32).collect()
}

fn vec3(v: &Value) -> [f64; 3] {
    [0, 1, 2].map(|i| v[i].as_f64().expect("coordinate"))
}

fn max_diff(name: &str, ours: &HostTensor<f32>, theirs: &[f32]) -> f32 {
    assert_eq!(ours.data.len(), theirs.len(), "{name}: size");
    let d = ours.data.iter().zip(theirs).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(d <= 1e-6, "{name}: max |diff| {d}");
    d
}

#[test]
fn duet_graph_map_on_random_worlds() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/duet_floyd.json");
    let fixture: Value = serde_json::from_str(&std::fs::read_to_string(path).expect("fixture")).expect("json");
    let worlds = fixture["worlds"].as_array().expect("worlds");
    let mut quirks = 0;
    let mut worst = [0.0f32; 4];
    for world in worlds {
        let positions: Vec<[f64; 3]> = world["positions"].as_array().expect("positions").iter().map(vec3).collect();
        let adjacency: Vec<Vec<usize>> = serde_json::from_value(world["adjacency"].clone()).expect("adjacency");
        let dim = world["dim"].as_u64().expect("dim") as usize;
        let n_tokens = world["tokens_per_step"].as_u64().expect("tokens") as usize;
        quirks += world["non_shortest_pairs"].as_u64().expect("count");
        let mut memory: Option<HybridMemory> = None;
        for (t, step) in world["steps"].as_array().expect("steps").iter().enumerate() {
            let vp = step["viewpoint"].as_str().expect("viewpoint");
            let i: usize = vp[2..].parse().expect("vpNNN");
            let obs = Observation {
                viewpoint: vp.to_owned(),
                position_in_world: positions[i],
                heading: step["heading"].as_f64().expect("heading"),
                elevation: step["elevation"].as_f64().expect("elevation"),
                candidates: adjacency[i]
                    .iter()
                    .map(|&j| Candidate { viewpoint_id: format!("vp{j:03}"), position_in_world: positions[j] })
                    .collect(),
            };
            let memory = memory.get_or_insert_with(|| HybridMemory::new(vp, MemoryConfig::default()).expect("memory"));
            memory.update_graph(&obs).expect("update_graph");
            let tokens = floats(&step["tokens"]);
            let pano = PanoramaTokens { embeds: &tokens, dim, view_lens: n_tokens, obj_lens: 0 };
            memory.record_step(t, &obs, &pano).expect("record_step");
            let inputs =
                build_policy_inputs(&[SampleInput { memory, observation: &obs, panorama: pano }]).expect("inputs");
            let vpids: Vec<Option<String>> = serde_json::from_value(step["gmap_vpids"].clone()).expect("vpids");
            assert_eq!(inputs.gmap_vpids[0], vpids, "step {t}: node order");
            let step_ids: Vec<i64> = serde_json::from_value(step["gmap_step_ids"].clone()).expect("step ids");
            assert_eq!(inputs.gmap_step_ids.data, step_ids, "step {t}: step ids");
            for (k, (name, ours)) in [
                ("gmap_pair_dists", &inputs.gmap_pair_dists),
                ("gmap_pos_fts", &inputs.gmap_pos_fts),
                ("vp_pos_fts", &inputs.vp_pos_fts),
                ("gmap_img_embeds", &inputs.gmap_img_embeds),
            ]
            .into_iter()
            .enumerate()
            {
                worst[k] = worst[k].max(max_diff(name, ours, &floats(&step[name])));
            }
        }
    }
    eprintln!(
        "random worlds: max |ours - DUET| pair_dists {:.1e}, gmap_pos_fts {:.1e}, vp_pos_fts {:.1e}, img_embeds {:.1e}",
        worst[0], worst[1], worst[2], worst[3]
    );
    assert!(quirks > 0, "the fixture exercises FloydGraph's non-shortest distances");
}

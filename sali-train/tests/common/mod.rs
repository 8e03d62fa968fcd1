//! The fixture world and a synthetic feature file of it, shared by the policy tests.

use std::path::{Path, PathBuf};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sali_env::view_angles;
use sali_policy::{FeatureWriter, ObjectRecord};
use sali_train::{MlmVocab, read_bboxes};

pub const D: usize = 16;
pub const C: usize = 6;

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub fn world_dir() -> PathBuf {
    root().join("fixtures/world")
}

pub fn vocab() -> PathBuf {
    root().join("fixtures/vocab.txt")
}

pub fn vocab_len() -> usize {
    MlmVocab::from_vocab_file(&vocab()).unwrap().random_range.1 as usize
}

/// A feature file of the whole fixture world written directly: seeded random view features, semantics a fixed
/// softmax of them (so MRC is learnable), objects from `BBoxes.json` with a feature per object name.
pub fn write_features(path: &Path, d: usize) {
    let world = world_dir();
    let connectivity = sali_eval::Connectivity::load_all(&world.join("connectivity")).unwrap();
    let bboxes = read_bboxes(&world).unwrap().expect("fixture world has BBoxes.json");
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let w: Vec<f32> = (0..C * d).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let name_feature = |name: &str| -> Vec<f32> {
        let mut r =
            ChaCha8Rng::seed_from_u64(name.bytes().fold(7u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64)));
        (0..d).map(|_| r.random_range(-1.0f32..1.0)).collect()
    };
    let mut writer = FeatureWriter::new(d, C);
    let mut graphs: Vec<_> = connectivity.graphs().collect();
    graphs.sort_by(|a, b| a.scan().cmp(b.scan()));
    for g in graphs {
        for n in 0..g.len() as u32 {
            let vp = g.id(n);
            // A viewpoint's views share most of their feature, as real neighbouring views do: MRC can then infer a
            // masked view's classes from the others.
            let base: Vec<f32> = (0..d).map(|_| rng.random_range(-1.5f32..1.5)).collect();
            let views: Vec<f32> = (0..36 * d).map(|k| base[k % d] + rng.random_range(-0.3f32..0.3)).collect();
            let mut sem = Vec::with_capacity(36 * C);
            for v in 0..36 {
                let logits: Vec<f32> = (0..C).map(|c| (0..d).map(|k| w[c * d + k] * views[v * d + k]).sum()).collect();
                let max = logits.iter().cloned().fold(f32::MIN, f32::max);
                let e: Vec<f32> = logits.iter().map(|l| (l - max).exp()).collect();
                let z: f32 = e.iter().sum();
                sem.extend(e.iter().map(|x| x / z));
            }
            let mut objects = vec![];
            if let Some(objs) = bboxes.get(&format!("{}_{vp}", g.scan())) {
                let mut ids: Vec<&String> = objs.keys().collect();
                ids.sort();
                for id in ids {
                    let o = &objs[id];
                    let (Some(&view), Some(b)) = (o.visible_pos.first(), o.bbox2d.first()) else { continue };
                    let (h, e) = view_angles(view as usize);
                    objects.push(ObjectRecord {
                        id: id.clone(),
                        feature: name_feature(&o.name),
                        direction: [h as f32, e as f32],
                        size: [b[2] as f32, b[3] as f32],
                    });
                }
            }
            writer.push(g.scan(), vp, &views, &sem, &objects).unwrap();
        }
    }
    writer.write(path).unwrap();
}

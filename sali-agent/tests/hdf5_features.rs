//! DUET's HDF5 feature files (`../shared/reference/duet-real-scans/`, written by h5py): layout, slicing, object
//! attributes against `BBoxes.json`, and every refusal naming what is wrong.

use std::path::{Path, PathBuf};

use sali_agent::{AgentError, FeatureSource, Hdf5FeatureConfig, Hdf5FeatureError, Hdf5Features};

const VIEWS: &str = "pth_vit_base_patch16_224_imagenet.hdf5";
const OBJECTS: &str = "obj.avg.top3.min80_vit_base_patch16_224_imagenet.hdf5";
const SCANS: [&str; 4] = ["EU6Fwq7SyZv", "X7HyMhZNoso", "x8F5xyUWy9e", "zsNo4HB9uLZ"];

fn dir() -> Option<PathBuf> {
    sali_testkit::shared("reference/duet-real-scans")
}

fn config(dir: &Path, width: usize, objects: bool) -> Hdf5FeatureConfig {
    Hdf5FeatureConfig {
        views: dir.join(VIEWS),
        objects: objects.then(|| dir.join(OBJECTS)),
        image_feat_size: width,
        obj_feat_size: if objects { width } else { 0 },
        max_objects: None,
    }
}

/// The included viewpoints of the reference's scans, in connectivity order.
fn viewpoints() -> Option<Vec<(String, String)>> {
    let conn = sali_testkit::shared("data/matterport/connectivity")?;
    let mut out = Vec::new();
    for scan in SCANS {
        let path = conn.join(format!("{scan}_connectivity.json"));
        for r in sali_eval::connectivity::read_records(&path).expect("records") {
            if r.included {
                out.push((scan.to_owned(), r.image_id));
            }
        }
    }
    Some(out)
}

fn hdf5_err(e: AgentError) -> Hdf5FeatureError {
    match e {
        AgentError::Hdf5(e) => *e,
        other => panic!("not an HDF5 error: {other}"),
    }
}

#[test]
fn every_viewpoint_has_36_rows_and_slicing_keeps_the_first_columns() {
    let (Some(dir), Some(vps)) = (dir(), viewpoints()) else { return };
    let full = Hdf5Features::open(config(&dir, 32, false)).expect("open");
    let cut = Hdf5Features::open(config(&dir, 12, false)).expect("open");
    assert_eq!(vps.len(), 258, "the README's key count");
    for (scan, vp) in &vps {
        let f = full.features(scan, vp).expect("features");
        assert_eq!((f.dim, f.views.len()), (32, 36 * 32));
        assert!(f.objects.is_empty());
        let c = cut.features(scan, vp).expect("features");
        for ix in 0..36 {
            assert_eq!(c.view(ix), &f.view(ix)[..12], "{scan}_{vp} row {ix}");
        }
    }
    // Every node has its own signature g (rows = g + 0.7 n): two viewpoints never share a row.
    let (a, b) = (full.features(&vps[0].0, &vps[0].1).expect("a"), full.features(&vps[1].0, &vps[1].1).expect("b"));
    assert_ne!(a.view(0), b.view(0));
}

#[test]
fn objects_follow_bboxes_json() {
    let (Some(dir), Some(vps), Some(bboxes)) = (dir(), viewpoints(), sali_testkit::shared("data/reverie/BBoxes.json"))
    else {
        return;
    };
    let bboxes: sali_eval::BBoxesFile =
        serde_json::from_str(&std::fs::read_to_string(bboxes).expect("read")).expect("BBoxes.json");
    let features = Hdf5Features::open(config(&dir, 32, true)).expect("open");
    let (mut keys, mut objects) = (0, 0);
    let fpx = 240.0 / (60f64.to_radians() / 2.0).tan();
    for (scan, vp) in &vps {
        let got = features.features(scan, vp).expect("features");
        let mut want: Vec<(i64, &sali_eval::BBoxObject)> = bboxes
            .get(&format!("{scan}_{vp}"))
            .map(|m| {
                m.iter().filter(|(_, o)| !o.visible_pos.is_empty()).map(|(k, o)| (k.parse().expect("id"), o)).collect()
            })
            .unwrap_or_default();
        want.sort_by_key(|(k, _)| *k);
        let ids: Vec<String> = want.iter().map(|(k, _)| k.to_string()).collect();
        let got_ids: Vec<&str> = got.objects.iter().map(|o| o.obj_id.as_str()).collect();
        assert_eq!(got_ids, ids, "{scan}_{vp}: obj_ids (strings, sorted by integer id)");
        for (o, (_, b)) in got.objects.iter().zip(&want) {
            // The view where the box is largest (the first on ties), as the generator chose it.
            let k = (0..b.bbox2d.len()).fold(0, |best, k| {
                if b.bbox2d[k][2] * b.bbox2d[k][3] > b.bbox2d[best][2] * b.bbox2d[best][3] { k } else { best }
            });
            let (ix, [x, y, w, h]) = (b.visible_pos[k] as usize, b.bbox2d[k]);
            let (cx, cy) = (x as f64 + w as f64 / 2.0 - 320.0, y as f64 + h as f64 / 2.0 - 240.0);
            let heading = ((ix % 12) as f64 * 30f64.to_radians() + cx.atan2(fpx)).rem_euclid(std::f64::consts::TAU);
            let elevation = ((ix / 12) as f64 - 1.0) * 30f64.to_radians() - cy.atan2(cx.hypot(fpx));
            assert!((o.heading - f64::from(heading as f32)).abs() <= 1e-6, "{scan}_{vp} {}: heading", o.obj_id);
            assert!((o.elevation - f64::from(elevation as f32)).abs() <= 1e-6, "{scan}_{vp} {}: elevation", o.obj_id);
            let (w, h) = (w as f32, h as f32);
            assert_eq!(o.box_fts, [h / 480.0, w / 640.0, (h * w) / (480.0 * 640.0)], "{scan}_{vp} {}", o.obj_id);
            assert_eq!(o.feature.len(), 32);
        }
        keys += usize::from(!got.objects.is_empty());
        objects += got.objects.len();
    }
    assert_eq!((keys, objects), (194, 871), "the README's object keys and objects");
}

#[test]
fn bad_input_names_the_item() {
    let Some(dir) = dir() else { return };
    let features = Hdf5Features::open(config(&dir, 32, false)).expect("open");
    let (scan, vp) = ("zsNo4HB9uLZ", "0000000000000000000000000000beef");
    let err = hdf5_err(features.features(scan, vp).expect_err("no such key"));
    assert!(matches!(err, Hdf5FeatureError::MissingKey { .. }), "{err}");
    assert!(err.to_string().contains(scan) && err.to_string().contains(vp), "{err}");

    let known = "zsNo4HB9uLZ_6416ac70316f44d1ae7ec5a3029b1703";
    let (s, v) = known.split_once('_').expect("key");
    // Wider than the file: DUET's slice cannot widen, so the dataset is named with its shape.
    let wide = Hdf5Features::open(config(&dir, 64, false)).expect("open");
    let err = hdf5_err(wide.features(s, v).expect_err("too narrow"));
    assert!(
        matches!(&err, Hdf5FeatureError::Shape { dataset, found, .. } if dataset == known && found == &[36, 32]),
        "{err}"
    );
    // The object file as a view file: its datasets are [n_obj, 32], not [36, _].
    let swapped =
        Hdf5Features::open(Hdf5FeatureConfig { views: dir.join(OBJECTS), ..config(&dir, 32, false) }).expect("open");
    let err = hdf5_err(swapped.features(s, v).expect_err("wrong rows"));
    assert!(matches!(&err, Hdf5FeatureError::Shape { dataset, .. } if dataset == known), "{err}");

    // Not HDF5 at all.
    let tmp = tempfile::tempdir().expect("tmp");
    let junk = tmp.path().join("junk.hdf5");
    std::fs::write(&junk, b"not an hdf5 file").expect("write");
    let err = Hdf5Features::open(Hdf5FeatureConfig { views: junk, ..config(&dir, 32, false) }).expect_err("junk");
    assert!(matches!(err, Hdf5FeatureError::Open { .. }), "{err}");

    // A file whose float32 datatype messages are patched to int32: the dtype is refused, the dataset named.
    let mut bytes = std::fs::read(dir.join(VIEWS)).expect("read");
    let float32 = [0x11u8, 0x20, 0x1f, 0x00, 0x04, 0x00, 0x00, 0x00];
    let int32 = [0x10u8, 0x08, 0x00, 0x00, 0x04, 0x00, 0x00, 0x00];
    let mut patched = 0;
    for k in 0..bytes.len().saturating_sub(float32.len()) {
        if bytes[k..k + float32.len()] == float32 {
            bytes[k..k + float32.len()].copy_from_slice(&int32);
            patched += 1;
        }
    }
    assert!(patched >= 258, "{patched} float32 datatype messages");
    let ints = tmp.path().join("ints.hdf5");
    std::fs::write(&ints, &bytes).expect("write");
    let f = Hdf5Features::open(Hdf5FeatureConfig { views: ints, ..config(&dir, 32, false) }).expect("open");
    let err = hdf5_err(f.features(s, v).expect_err("int32"));
    assert!(matches!(&err, Hdf5FeatureError::Dtype { dataset, .. } if dataset == known), "{err}");

    // Object and view widths must agree (the trait serves both at one width).
    let err =
        Hdf5Features::open(Hdf5FeatureConfig { obj_feat_size: 16, ..config(&dir, 32, true) }).expect_err("widths");
    assert!(matches!(err, Hdf5FeatureError::Config(_)), "{err}");
}

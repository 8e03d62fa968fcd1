//! `cargo xtask eval --connectivity ...`: a DUET checkpoint on real scans with DUET's HDF5 features writes DUET's
//! submission byte for byte and DUET's metrics; bad input exits with code 2 and names the item.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

struct Reference {
    dir: PathBuf,
    connectivity: PathBuf,
    small: PathBuf,
    small_reverie: PathBuf,
}

fn reference() -> Option<Reference> {
    Some(Reference {
        dir: sali_testkit::shared("reference/duet-real-scans")?,
        connectivity: sali_testkit::shared("data/matterport/connectivity")?,
        small: sali_testkit::shared("reference/duet-small")?,
        small_reverie: sali_testkit::shared("reference/duet-small-reverie")?,
    })
}

fn eval(args: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask")).arg("eval").args(args).output().expect("run xtask")
}

fn p(s: &str) -> &Path {
    Path::new(s)
}

#[test]
fn r2r_from_duets_pt_checkpoint() {
    let Some(r) = reference() else { return };
    let tmp = tempfile::tempdir().expect("tmp");
    let out = eval(&[
        p("--connectivity"),
        &r.connectivity,
        p("--annotations"),
        &r.dir.join("R2R_val_unseen_enc.json"),
        p("--features"),
        &r.dir.join("pth_vit_base_patch16_224_imagenet.hdf5"),
        p("--checkpoint"),
        &r.small.join("checkpoint.pt"),
        p("--config"),
        &r.small.join("config.json"),
        p("--out"),
        tmp.path(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let ours = std::fs::read(tmp.path().join("submit_val_unseen.json")).expect("submission");
    assert!(ours == std::fs::read(r.dir.join("r2r_submit_val_unseen.json")).expect("DUET's"), "not DUET's bytes");
    // DUET's own eval_metrics (summary.json) on the same trajectories, scored by sali-eval's DUET protocol.
    let metrics = std::fs::read_to_string(tmp.path().join("metrics_submit_val_unseen.json")).expect("metrics");
    let printed: serde_json::Value = serde_json::from_str(&metrics).expect("metrics json");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(r.dir.join("summary.json")).expect("summary")).expect("json");
    let duet = &summary["r2r"]["metrics"];
    for (ours, theirs, scale) in [
        ("tl", "lengths", 1.0),
        ("ne", "nav_error", 1.0),
        ("sr", "sr", 100.0),
        ("osr", "oracle_sr", 100.0),
        ("spl", "spl", 100.0),
        ("ndtw", "nDTW", 100.0),
        ("cls", "CLS", 100.0),
    ] {
        let (a, b) = (printed[ours].as_f64().map(|a| a * scale), duet[theirs].as_f64());
        assert!(a.zip(b).is_some_and(|(a, b)| (a - b).abs() < 1e-9), "{ours}: {a:?} vs DUET's {theirs} {b:?}");
    }
}

#[test]
fn reverie_needs_its_object_features_and_bad_files_exit_2() {
    let Some(r) = reference() else { return };
    let tmp = tempfile::tempdir().expect("tmp");
    let weights = r.small_reverie.join("weights.safetensors");
    let config = r.small_reverie.join("config.json");
    let annotations = r.dir.join("REVERIE_val_unseen_enc.json");
    let features = r.dir.join("pth_vit_base_patch16_224_imagenet.hdf5");
    let base = |extra: &[&Path]| {
        let mut args: Vec<&Path> = vec![
            p("--connectivity"),
            &r.connectivity,
            p("--annotations"),
            &annotations,
            p("--checkpoint"),
            &weights,
            p("--config"),
            &config,
            p("--out"),
            tmp.path(),
        ];
        args.extend_from_slice(extra);
        eval(&args)
    };
    let out = base(&[p("--features"), &features]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--object-features"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let objects = r.dir.join("obj.avg.top3.min80_vit_base_patch16_224_imagenet.hdf5");
    let bboxes = sali_testkit::shared("data/reverie/BBoxes.json").expect("BBoxes.json");
    let missing = tmp.path().join("no_such.hdf5");
    let out = base(&[p("--features"), &missing, p("--object-features"), &objects, p("--bboxes"), &bboxes]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no_such.hdf5"), "{}", String::from_utf8_lossy(&out.stderr));

    let out = base(&[p("--features"), &features, p("--object-features"), &objects, p("--bboxes"), &bboxes]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let ours = std::fs::read(tmp.path().join("submit_val_unseen_dynamic.json")).expect("submission");
    let theirs = std::fs::read(r.dir.join("reverie_submit_val_unseen_dynamic.json")).expect("DUET's");
    assert!(ours == theirs, "not DUET's bytes");
}

//! The simulator over a generated world: episodes, steps, candidates, observations, on-disk panoramas.

mod common;

use sali_env::{
    DiskSource, EnvError, ObservationConfig, ObservationSource, PanoramaConfig, RenderSource, Simulator, Split,
    ViewConfig, nearest_view, write_panorama_pngs,
};
use sali_eval::{Connectivity, ScanGraph};

fn simulator() -> Simulator<RenderSource> {
    let world = common::small_world();
    let graphs = world
        .houses
        .iter()
        .map(|h| ScanGraph::from_records(&h.house.scan, &h.records, std::path::Path::new("mem")).unwrap());
    let source = RenderSource::new(
        world.houses.iter().map(|h| (h.house.clone(), h.records.clone())),
        PanoramaConfig { height: 32 },
        ViewConfig { width: 32, height: 24, vfov_degrees: 60.0 },
    );
    Simulator::new(Connectivity::from_graphs(graphs), source)
}

#[test]
fn follows_an_annotated_path_and_refuses_jumps() {
    let world = common::small_world();
    let ep = &world.r2r[&Split::ValUnseen][0];
    let mut sim = simulator();
    assert!(matches!(sim.observation(&ObservationConfig::default()), Err(EnvError::NoEpisode)));
    assert!(matches!(sim.step(&ep.path[1]), Err(EnvError::NoEpisode)));
    sim.new_episode(&ep.scan, &ep.path[0], ep.heading).unwrap();
    // The goal is at least four edges away: not adjacent.
    let last = ep.path.last().unwrap();
    match sim.step(last) {
        Err(EnvError::NotAdjacent { from, to, .. }) => {
            assert_eq!((from.as_str(), to.as_str()), (ep.path[0].as_str(), last.as_str()))
        }
        other => panic!("expected NotAdjacent, got {other:?}"),
    }
    for next in &ep.path[1..] {
        let obs = sim.observation(&ObservationConfig::default()).unwrap();
        let candidate = obs.candidates.iter().find(|c| &c.viewpoint == next).expect("next viewpoint is a candidate");
        assert_eq!(candidate.view_index, nearest_view(candidate.heading, candidate.elevation));
        assert!(candidate.distance > 0.5 && candidate.distance < 4.5);
        assert!(candidate.relative_heading.abs() <= std::f64::consts::PI);
        sim.step(next).unwrap();
        assert!((sim.state().unwrap().heading - candidate.heading).abs() < 1e-12);
    }
    assert_eq!(&sim.state().unwrap().viewpoint, last);
    assert_eq!(sim.state().unwrap().steps, ep.path.len() - 1);
    let obs = sim.observation(&ObservationConfig { views: true }).unwrap();
    assert_eq!(obs.views.as_ref().map(|v| v.len()), Some(36));
    assert_eq!((obs.panorama.height, obs.panorama.width), (32, 64));
}

#[test]
fn unknown_ids_are_typed_errors() {
    let world = common::small_world();
    let h = &world.houses[0];
    let mut sim = simulator();
    assert!(matches!(sim.new_episode("NoSuchScan0", "x", 0.0), Err(EnvError::UnknownScan { .. })));
    match sim.new_episode(&h.house.scan, "deadbeef", 0.0) {
        Err(EnvError::UnknownViewpoint { viewpoint, .. }) => assert_eq!(viewpoint, "deadbeef"),
        other => panic!("expected UnknownViewpoint, got {other:?}"),
    }
    assert!(matches!(
        sim.new_episode(&h.house.scan, &h.graph.viewpoints[0].id, f64::NAN),
        Err(EnvError::InvalidConfig { .. })
    ));
    sim.new_episode(&h.house.scan, &h.graph.viewpoints[0].id, 0.0).unwrap();
    assert!(matches!(sim.step("deadbeef"), Err(EnvError::UnknownViewpoint { .. })));
}

#[test]
fn panoramas_round_trip_through_png_files() {
    let world = common::small_world();
    let h = &world.houses[1];
    let sim = simulator();
    let vp = &h.graph.viewpoints[2].id;
    let rendered = sim.source().panorama(&h.house.scan, vp).unwrap();
    let dir = tempfile::tempdir().unwrap();
    write_panorama_pngs(&rendered, dir.path(), &h.house.scan, vp).unwrap();
    let disk = DiskSource::new(dir.path(), ViewConfig { width: 16, height: 12, vfov_degrees: 60.0 });
    let read = disk.panorama(&h.house.scan, vp).unwrap();
    assert_eq!(read.rgb, rendered.rgb);
    assert_eq!(read.semantic, rendered.semantic);
    assert_eq!(read.instance, rendered.instance);
    let max_err = read.depth.iter().zip(&rendered.depth).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(max_err <= 0.000_126, "depth error {max_err} m exceeds half a 0.25 mm step");
    assert_eq!(disk.views(&h.house.scan, vp).unwrap().len(), 36);

    assert!(matches!(disk.panorama(&h.house.scan, "deadbeef"), Err(EnvError::UnknownViewpoint { .. })));
    assert!(matches!(disk.panorama("NoSuchScan0", vp), Err(EnvError::UnknownScan { .. })));
    std::fs::write(dir.path().join(&h.house.scan).join(format!("{vp}_depth.png")), b"not a png").unwrap();
    assert!(matches!(disk.panorama(&h.house.scan, vp), Err(EnvError::Image { .. })));
    // An 8-bit depth image is the wrong format.
    let wrong = image::GrayImage::new(64, 32);
    wrong.save(dir.path().join(&h.house.scan).join(format!("{vp}_depth.png"))).unwrap();
    match disk.panorama(&h.house.scan, vp) {
        Err(EnvError::Image { message, .. }) => assert!(message.contains("16-bit"), "{message}"),
        other => panic!("expected an image error, got {other:?}"),
    }
}

#[test]
fn runs_on_real_matterport_graphs() {
    let Some(r2r) = common::shared_file("data/r2r/R2R_val_unseen.json") else { return };
    let Some(dir) = common::shared_file("data/matterport/connectivity") else { return };
    let annotations = sali_eval::Annotations::load_r2r(&[&r2r]).unwrap();
    let id = &annotations.official_ids()[0];
    let gt = annotations.get(id).unwrap();
    let connectivity = Connectivity::load(&dir, &[gt.scan.to_string()]).unwrap();
    let empty = tempfile::tempdir().unwrap();
    let mut sim = Simulator::new(connectivity, DiskSource::new(empty.path(), ViewConfig::default()));
    sim.new_episode(&gt.scan, &gt.path[0], 0.0).unwrap();
    for next in &gt.path[1..] {
        assert!(sim.candidates().unwrap().iter().any(|c| &c.viewpoint == next), "{next} is not a candidate");
        sim.step(next).unwrap();
    }
    // No panoramas on disk for real scans: a typed error, not a panic.
    assert!(matches!(sim.observation(&ObservationConfig::default()), Err(EnvError::UnknownScan { .. })));
}

#[test]
fn render_source_reads_a_world_directory() {
    let fixture = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/world"));
    let scans: Vec<String> =
        std::fs::read_to_string(fixture.join("connectivity/scans.txt")).unwrap().lines().map(String::from).collect();
    let source =
        RenderSource::from_world_dir(fixture, &scans[..1], PanoramaConfig { height: 16 }, ViewConfig::default())
            .unwrap();
    let records =
        sali_eval::connectivity::read_records(&fixture.join(format!("connectivity/{}_connectivity.json", scans[0])))
            .unwrap();
    let first = source.panorama(&scans[0], &records[0].image_id).unwrap();
    let again = source.panorama(&scans[0], &records[0].image_id).unwrap();
    assert!(std::sync::Arc::ptr_eq(&first, &again), "the second request is served from the cache");
    assert!(matches!(source.panorama(&scans[0], "deadbeef"), Err(EnvError::UnknownViewpoint { .. })));
    assert!(matches!(
        RenderSource::from_world_dir(
            fixture,
            &["NoSuchScan0".into()],
            PanoramaConfig::default(),
            ViewConfig::default()
        ),
        Err(EnvError::UnknownScan { .. })
    ));
}

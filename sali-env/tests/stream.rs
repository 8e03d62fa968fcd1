//! The streaming data API: determinism, frames equal to the renderer's, targets one and two steps ahead, errors.

mod common;

use std::collections::BTreeSet;

use sali_env::{
    EnvError, ImaginationConfig, ImaginationSample, ImaginationSamples, PanoramaConfig, PathSource, Split, ViewConfig,
    WorldData, heading_between,
};

fn data() -> &'static WorldData {
    static DATA: std::sync::OnceLock<WorldData> = std::sync::OnceLock::new();
    DATA.get_or_init(|| WorldData::from_world(common::small_world()).unwrap())
}

fn config(source: PathSource) -> ImaginationConfig {
    ImaginationConfig {
        history: 3,
        panorama: PanoramaConfig { height: 12 },
        samples_per_epoch: 6,
        source,
        max_neighbours: None,
    }
}

fn collect(samples: ImaginationSamples<'_>) -> Vec<ImaginationSample> {
    samples.collect::<Result<Vec<_>, _>>().unwrap()
}

#[test]
fn same_seed_same_samples_whatever_the_threads_or_batches() {
    let c = config(PathSource::R2r);
    let a = collect(ImaginationSamples::new(data(), Split::Train, c, 5).unwrap());
    assert_eq!(a.len(), 6);
    let one_thread = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let b = one_thread.install(|| collect(ImaginationSamples::new(data(), Split::Train, c, 5).unwrap()));
    assert_eq!(a, b);
    let mut batched = ImaginationSamples::new(data(), Split::Train, c, 5).unwrap();
    let mut c_samples = Vec::new();
    while let Some(batch) = batched.next_batch(4) {
        c_samples.extend(batch.unwrap());
    }
    assert_eq!(a, c_samples);
    let other = collect(ImaginationSamples::new(data(), Split::Train, c, 6).unwrap());
    assert_ne!(a, other);
    let epoch1 = collect(ImaginationSamples::new(data(), Split::Train, c, 5).unwrap().with_epoch(1));
    assert_ne!(a, epoch1);
}

#[test]
fn frames_are_the_renderers_panoramas_at_the_poses() {
    let c = config(PathSource::R2r);
    let pano = c.panorama;
    for s in collect(ImaginationSamples::new(data(), Split::ValUnseen, c, 1).unwrap()) {
        let scene = data().scene(&s.scan).unwrap();
        assert!(!s.history.is_empty() && s.history.len() <= c.history);
        let frames = s.history.iter().chain([&s.next.view]).chain(s.neighbours.iter().map(|t| &t.view));
        for f in frames {
            let position = data().position(&s.scan, &f.viewpoint).unwrap();
            assert_eq!(f.pose.position, position);
            assert_eq!(*f.frame, scene.render_panorama(position, &pano).unwrap());
            assert!((0.0..std::f64::consts::TAU).contains(&f.pose.heading));
        }
        // Arrival headings along the history are those of the moves.
        for w in s.history.windows(2) {
            assert_eq!(w[1].pose.heading, heading_between(w[0].pose.position, w[1].pose.position));
        }
        let here = s.history.last().unwrap().pose.position;
        assert_eq!(s.next.view.pose.heading, heading_between(here, s.next.view.pose.position));
    }
    let views = data().views(&data().paths(Split::Train)[0].scan, "", &ViewConfig::default());
    assert!(matches!(views, Err(EnvError::UnknownViewpoint { .. })));
}

#[test]
fn history_follows_a_split_path_and_targets_are_one_and_two_steps_ahead() {
    for source in [PathSource::R2r, PathSource::RandomWalk { steps: [2, 5] }] {
        let mut c = config(source);
        c.samples_per_epoch = 12;
        for s in collect(ImaginationSamples::new(data(), Split::Train, c, 3).unwrap()) {
            let graph = data().scan(&s.scan).unwrap().graph();
            let node = |vp: &str| graph.index_of(vp).unwrap();
            let ids: Vec<&str> =
                s.history.iter().map(|f| f.viewpoint.as_str()).chain([&*s.next.view.viewpoint]).collect();
            for w in ids.windows(2) {
                assert!(graph.has_edge(node(w[0]), node(w[1])), "{} -> {} is not an edge", w[0], w[1]);
            }
            if source == PathSource::R2r {
                let on_a_path = data().paths(Split::Train).iter().any(|p| {
                    p.scan == s.scan
                        && p.nodes.windows(ids.len()).any(|w| w.iter().zip(&ids).all(|(&n, id)| graph.id(n) == *id))
                });
                assert!(on_a_path, "history + next is not a stretch of a train path");
            }
            let current = node(&s.history.last().unwrap().viewpoint);
            let dist = graph.dijkstra(current);
            assert_eq!((s.next.hops, s.next.distance), (1, dist[node(&s.next.view.viewpoint) as usize]));
            let seen: BTreeSet<&str> = s.history.iter().map(|f| f.viewpoint.as_str()).collect();
            let one: BTreeSet<u32> = graph.neighbors(current).iter().map(|&(n, _)| n).collect();
            let two: BTreeSet<u32> = one
                .iter()
                .flat_map(|&n| graph.neighbors(n).iter().map(|&(m, _)| m))
                .filter(|m| *m != current && !one.contains(m))
                .collect();
            let expected: BTreeSet<(u32, usize)> = one
                .iter()
                .map(|&n| (n, 1))
                .chain(two.iter().map(|&n| (n, 2)))
                .filter(|(n, _)| !seen.contains(graph.id(*n)))
                .collect();
            let got: BTreeSet<(u32, usize)> = s.neighbours.iter().map(|t| (node(&t.view.viewpoint), t.hops)).collect();
            assert_eq!(got, expected);
            assert!(s.neighbours.windows(2).all(|w| (w[0].hops, w[0].distance) <= (w[1].hops, w[1].distance)));
            for t in &s.neighbours {
                assert_eq!(t.distance, dist[node(&t.view.viewpoint) as usize]);
            }
        }
    }
}

#[test]
fn a_world_directory_streams_the_same_samples_as_the_world() {
    let dir = tempfile::tempdir().unwrap();
    common::small_world().write(dir.path()).unwrap();
    let from_dir = WorldData::from_dir(dir.path()).unwrap();
    assert_eq!(from_dir.scans().collect::<Vec<_>>(), data().scans().collect::<Vec<_>>());
    let c = config(PathSource::R2r);
    let a = collect(ImaginationSamples::new(&from_dir, Split::Train, c, 9).unwrap());
    let b = collect(ImaginationSamples::new(data(), Split::Train, c, 9).unwrap());
    assert_eq!(a, b);
    // Released test paths hold only the start viewpoint: R2R sampling refuses, random walks work.
    let refused = ImaginationSamples::new(&from_dir, Split::Test, c, 9);
    assert!(matches!(refused, Err(EnvError::InvalidConfig { .. })));
    let walks = config(PathSource::RandomWalk { steps: [1, 3] });
    assert_eq!(collect(ImaginationSamples::new(&from_dir, Split::Test, walks, 9).unwrap()).len(), 6);
}

#[test]
fn bad_ids_and_configurations_are_typed_errors() {
    let d = data();
    let scan = d.scans().next().unwrap().to_owned();
    let pano = PanoramaConfig { height: 8 };
    assert!(
        matches!(d.panorama("NoSuchScan", "x", &pano), Err(EnvError::UnknownScan { scan }) if scan == "NoSuchScan")
    );
    assert!(matches!(
        d.panorama(&scan, "nope", &pano),
        Err(EnvError::UnknownViewpoint { viewpoint, .. }) if viewpoint == "nope"
    ));
    let vp = d.scan(&scan).unwrap().graph().id(0).to_owned();
    assert!(matches!(d.panorama(&scan, &vp, &PanoramaConfig { height: 0 }), Err(EnvError::InvalidConfig { .. })));
    let zero_view = ViewConfig { width: 0, ..ViewConfig::default() };
    assert!(matches!(d.views(&scan, &vp, &zero_view), Err(EnvError::InvalidConfig { .. })));
    let ok = config(PathSource::R2r);
    for bad in [
        ImaginationConfig { history: 0, ..ok },
        ImaginationConfig { panorama: PanoramaConfig { height: 0 }, ..ok },
        ImaginationConfig { max_neighbours: Some(0), ..ok },
        ImaginationConfig { source: PathSource::RandomWalk { steps: [0, 2] }, ..ok },
    ] {
        let err = ImaginationSamples::new(d, Split::Train, bad, 0).unwrap_err();
        assert!(matches!(err, EnvError::InvalidConfig { .. }), "{err}");
    }
    let panoramas = d.panoramas(&[(&scan, &vp), (&scan, "nope")], &pano);
    assert!(matches!(panoramas, Err(EnvError::UnknownViewpoint { .. })));
    assert_eq!(d.panoramas(&[(&scan, &vp)], &pano).unwrap()[0], d.panorama(&scan, &vp, &pano).unwrap());
}

#[test]
fn neighbour_cap_keeps_a_seeded_nearest_first_subset() {
    let c = ImaginationConfig { max_neighbours: Some(2), ..config(PathSource::R2r) };
    let capped = collect(ImaginationSamples::new(data(), Split::Train, c, 4).unwrap());
    let full = collect(ImaginationSamples::new(data(), Split::Train, config(PathSource::R2r), 4).unwrap());
    for (a, b) in capped.iter().zip(&full) {
        assert_eq!(a.history, b.history);
        assert!(a.neighbours.len() <= 2);
        assert!(a.neighbours.iter().all(|t| b.neighbours.contains(t)));
    }
}

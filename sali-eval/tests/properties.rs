//! Properties of the metrics on random graphs and trajectories.

use std::path::Path;

use proptest::prelude::*;
use sali_eval::{
    Annotations, Connectivity, EvalConfig, Evaluator, Protocol, R2rEpisode, ScanGraph, Submission, SubmissionItem,
    ViewpointRecord,
};

/// A random connected scan: a chain of `n` viewpoints plus random chords, positions on a jittered grid.
fn scan(n: usize, chords: &[(usize, usize)], jitter: &[f64]) -> Vec<ViewpointRecord> {
    let mut adj = vec![vec![false; n]; n];
    for i in 1..n {
        adj[i - 1][i] = true;
        adj[i][i - 1] = true;
    }
    for &(a, b) in chords {
        let (a, b) = (a % n, b % n);
        if a != b {
            adj[a][b] = true;
            adj[b][a] = true;
        }
    }
    (0..n)
        .map(|i| {
            let (x, y) = ((i % 4) as f64 * 2.0 + jitter[i % jitter.len()], (i / 4) as f64 * 2.0);
            ViewpointRecord {
                image_id: format!("v{i}"),
                pose: [1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, y, 0.0, 0.0, 1.0, 1.5, 0.0, 0.0, 0.0, 1.0],
                included: true,
                visible: adj[i].clone(),
                unobstructed: adj[i].clone(),
                height: 1.5,
            }
        })
        .collect()
}

fn floyd(graph: &ScanGraph) -> Vec<Vec<f64>> {
    let n = graph.len();
    let mut d = vec![vec![f64::INFINITY; n]; n];
    for (a, row) in d.iter_mut().enumerate() {
        row[a] = 0.0;
        for &(b, w) in graph.neighbors(a as u32) {
            row[b as usize] = w;
        }
    }
    for k in 0..n {
        for i in 0..n {
            for j in 0..n {
                let via = d[i][k] + d[k][j];
                if via < d[i][j] {
                    d[i][j] = via;
                }
            }
        }
    }
    d
}

fn walk(graph: &ScanGraph, start: u32, choices: &[usize]) -> Vec<String> {
    let mut at = start;
    let mut path = vec![graph.id(at).to_owned()];
    for &c in choices {
        let nb = graph.neighbors(at);
        at = nb[c % nb.len()].0;
        path.push(graph.id(at).to_owned());
    }
    path
}

proptest! {
    #[test]
    fn dijkstra_matches_floyd_warshall(
        n in 2usize..24,
        chords in prop::collection::vec((0usize..24, 0usize..24), 0..30),
        jitter in prop::collection::vec(-0.4f64..0.4, 1..8),
    ) {
        let records = scan(n, &chords, &jitter);
        let graph = ScanGraph::from_records("s", &records, Path::new("s.json")).unwrap();
        let fw = floyd(&graph);
        for (s, fw_row) in fw.iter().enumerate() {
            let d = graph.dijkstra(s as u32);
            for (t, (&dt, &expect)) in d.iter().zip(fw_row).enumerate() {
                prop_assert!((dt - expect).abs() < 1e-9);
                // Symmetric up to rounding only: summation runs outward from the source.
                prop_assert!((dt - graph.dijkstra(t as u32)[s]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn metrics_are_bounded_and_perfect_on_the_reference(
        n in 3usize..20,
        chords in prop::collection::vec((0usize..20, 0usize..20), 0..20),
        gt_choices in prop::collection::vec(0usize..8, 1..6),
        agent_choices in prop::collection::vec(0usize..8, 0..10),
    ) {
        let records = scan(n, &chords, &[0.1, -0.2, 0.3]);
        let graph = ScanGraph::from_records("s", &records, Path::new("s.json")).unwrap();
        let reference = walk(&graph, 0, &gt_choices);
        prop_assume!(reference.first() != reference.last());
        let agent = walk(&graph, 0, &agent_choices);
        let episode = R2rEpisode {
            distance: None, scan: "s".into(), path_id: 1, path: reference.clone(), heading: 0.0,
            instructions: vec!["a".into(), "b".into(), "c".into()],
        };
        let ann = Annotations::r2r(&[episode]);
        let conn = Connectivity::from_graphs([graph]);
        let item = |k: usize, path: &[String]| SubmissionItem {
            instr_id: format!("1_{k}"), trajectory: path.iter().map(|v| (v.clone(), 0.0, 0.0)).collect(), pred_obj_id: None,
        };
        let sub = Submission { predictions: vec![(&item(0, &reference)).into(), (&item(1, &agent)).into(), (&item(2, &agent)).into()] };
        for protocol in [Protocol::Official, Protocol::Duet] {
            let report = Evaluator::new(&conn, &ann, None).evaluate(&sub, &EvalConfig { protocol, allow_jumps: false }).unwrap();
            let exact = &report.items[0];
            prop_assert_eq!(exact.nav_error, 0.0);
            prop_assert_eq!(exact.ndtw, 1.0);
            prop_assert!((exact.cls - 1.0).abs() < 1e-12);
            if protocol == Protocol::Duet { prop_assert_eq!(exact.spl, 1.0); }
            for it in &report.items {
                for v in [it.spl, it.ndtw, it.sdtw, it.cls, it.success, it.oracle_success] {
                    prop_assert!((0.0..=1.0 + 1e-12).contains(&v), "{:?}", it);
                }
                prop_assert!(it.spl <= it.success);
                prop_assert!(it.oracle_error <= it.nav_error);
                prop_assert!(it.trajectory_length >= 0.0 && it.nav_error >= 0.0);
            }
            prop_assert!(report.summary.spl <= report.summary.sr + 1e-12);
            prop_assert!(report.summary.sr <= report.summary.osr);
        }
    }
}

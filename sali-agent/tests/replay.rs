//! check-parity's closed loop through the agent's driver: DUET's recorded rollouts, candle in the loop.

use candle_core::Device;
use sali_policy::duet::parity::{Tolerances, load_reference_model};

fn replay(folder: &str) {
    let Some(dir) = sali_testkit::shared(&format!("reference/{folder}")) else { return };
    let model = load_reference_model(&dir, &Device::Cpu).expect("model");
    let report = sali_agent::replay::check(&model, &dir, Tolerances { embeds: 2e-5, logits: 1e-5 })
        .expect("replay")
        .expect("scene.json");
    assert!(report.notes.is_empty(), "{:?}", report.notes);
    // Both rollouts: per-step inputs and outputs, then the trajectory and stop-probability rows.
    for kind in ["episode", "batch"] {
        let label = format!("closed-loop {kind}");
        assert!(report.rows.iter().any(|r| r.file == label && r.name == "trajectory"), "{label}");
        assert!(report.rows.iter().filter(|r| r.file == label).count() > 20, "{label}");
    }
    let failed: Vec<_> = report.rows.iter().filter(|r| !r.passed()).collect();
    assert!(failed.is_empty(), "{failed:?}");
}

#[test]
fn duet_small_r2r_rollouts_replay_exactly() {
    replay("duet-small");
}

#[test]
fn duet_small_reverie_rollouts_replay_exactly() {
    replay("duet-small-reverie");
}

//! The loop end to end on the committed fixture world with a small seeded random policy.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use candle_core::Device;
use sali_agent::{
    Agent, AgentConfig, AgentError, EndRule, Episode, EpisodeResult, FeatureSource, Feedback, HistogramConfig,
    SemanticHistogramFeatures, TaskKind, ViewpointFeatures, load_episodes, submission_json,
};
use sali_env::{ObservationSource, PanoramaConfig, RenderSource, ViewConfig, WorldData};
use sali_eval::{
    Annotations, BBoxesFile, Connectivity, EvalConfig, Evaluator, ObjectVisibility, Protocol, Submission,
    SubmissionFormat,
};
use sali_policy::BertTokenizer;
use sali_policy::{Config, GlocalTextPathNavCMT, Weights};

const DIM: usize = 64;

fn world_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/world")
}

struct Fixture {
    model: GlocalTextPathNavCMT,
    tokenizer: BertTokenizer,
    features: SemanticHistogramFeatures,
    connectivity: Connectivity,
    source: Arc<dyn ObservationSource>,
}

fn fixture(task: TaskKind) -> Fixture {
    let dir = world_dir();
    let vocab = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/vocab.txt");
    let tokenizer = BertTokenizer::from_vocab_file(&vocab, 200).expect("vocab");
    let vocab_size = std::fs::read_to_string(&vocab).expect("vocab text").lines().count();
    let cfg = Config {
        vocab_size,
        max_position_embeddings: 256,
        image_feat_size: DIM,
        obj_feat_size: if task == TaskKind::Reverie { DIM } else { 0 },
        ..Config::tiny()
    };
    let weights = Weights::random(11, 0.2, &Device::Cpu);
    let model = GlocalTextPathNavCMT::load(weights.root(), &cfg).expect("model");
    let data = Arc::new(WorldData::from_dir(&dir).expect("world"));
    let bboxes: Option<BBoxesFile> = (task == TaskKind::Reverie).then(|| {
        serde_json::from_slice(&std::fs::read(dir.join("reverie/BBoxes.json")).expect("bboxes")).expect("bboxes json")
    });
    let features = SemanticHistogramFeatures::new(
        data.clone(),
        bboxes,
        HistogramConfig { dim: DIM, ..HistogramConfig::default() },
    )
    .expect("features");
    let connectivity = Connectivity::load_all(&dir.join("connectivity")).expect("connectivity");
    let scans: Vec<String> = data.scans().map(str::to_owned).collect();
    let source: Arc<dyn ObservationSource> = Arc::new(
        RenderSource::from_world_dir(&dir, &scans, PanoramaConfig { height: 16 }, ViewConfig::default())
            .expect("source"),
    );
    Fixture { model, tokenizer, features, connectivity, source }
}

impl Fixture {
    fn agent(&self, config: AgentConfig) -> Agent<'_> {
        Agent {
            model: (&self.model).into(),
            tokenizer: &self.tokenizer,
            features: &self.features,
            connectivity: &self.connectivity,
            source: Some(self.source.clone()),
            imagination: None,
            config,
        }
    }
}

fn episodes(task: TaskKind, n: usize) -> Vec<Episode> {
    let all = load_episodes(&world_dir(), task, "val_unseen").expect("episodes");
    // Every third instruction: distinct paths, several scans.
    all.into_iter().step_by(3).take(n).collect()
}

fn config(feedback: Feedback, end: EndRule) -> AgentConfig {
    AgentConfig { batch_size: 3, feedback, end, ..AgentConfig::default() }
}

/// Every trajectory starts at its start, moves only along graph edges, and ends by one of DUET's rules.
fn check_invariants(f: &Fixture, eps: &[Episode], results: &[EpisodeResult], max_action_len: usize) {
    assert_eq!(results.len(), eps.len());
    for (ep, r) in eps.iter().zip(results) {
        assert_eq!(r.instr_id, ep.instr_id);
        let path = r.record.path();
        assert_eq!(path[0], ep.start, "{}", ep.instr_id);
        let graph = f.connectivity.graph(&ep.scan).expect("graph");
        for w in path.windows(2) {
            let (a, b) = (graph.index_of(&w[0]).expect("a"), graph.index_of(&w[1]).expect("b"));
            assert!(graph.has_edge(a, b), "{}: {} -> {} is not an edge", ep.instr_id, w[0], w[1]);
        }
        assert!(!r.record.steps.is_empty() && r.record.steps.len() <= max_action_len, "{}", ep.instr_id);
        assert!(r.record.end.is_some(), "{}", ep.instr_id);
        for s in &r.record.steps {
            assert!((0.0..=1.0).contains(&s.stop_prob), "{}: stop prob {}", ep.instr_id, s.stop_prob);
            assert!(s.action < s.gmap_vpids.len());
        }
    }
}

fn evaluate(f: &Fixture, task: TaskKind, results: &[EpisodeResult]) -> sali_eval::Report {
    let items = submission_json(results, &f.connectivity, task).expect("submission");
    let text = serde_json::to_string(&items).expect("json");
    let sub = Submission::from_json_str(Path::new("submit.json"), &text, SubmissionFormat::Auto).expect("round trip");
    assert_eq!(sub.predictions.len(), results.len());
    for (p, r) in sub.predictions.iter().zip(results) {
        assert_eq!(p.path, r.record.path());
    }
    let file = sali_agent::annotation_path(&world_dir(), task, "val_unseen");
    let (ann, vis) = match task {
        TaskKind::R2r => (Annotations::load_r2r(&[&file]).expect("ann"), None),
        TaskKind::Reverie => (
            Annotations::load_reverie(&[&file]).expect("ann"),
            Some(ObjectVisibility::load(&world_dir().join("reverie/BBoxes.json")).expect("vis")),
        ),
    };
    // DUET's protocol scores the instructions submitted (the official one wants the whole split); no jumps allowed.
    let config = EvalConfig { protocol: Protocol::Duet, allow_jumps: false };
    Evaluator::new(&f.connectivity, &ann, vis.as_ref()).evaluate(&sub, &config).expect("evaluate")
}

#[test]
fn argmax_batch_runs_end_to_end_with_duet_invariants() {
    let f = fixture(TaskKind::R2r);
    let eps = episodes(TaskKind::R2r, 5);
    let cfg = config(Feedback::Argmax, EndRule::BestStopProbability);
    let mut batches = Vec::new();
    let results = f.agent(cfg).run(&eps, &mut |done| batches.push(done)).expect("run");
    assert_eq!(batches, [3, 5]);
    check_invariants(&f, &eps, &results, cfg.max_action_len);
    assert!(results.iter().any(|r| r.record.legs.len() > 2), "no episode moved twice: the edge checks saw nothing");
    // DUET's end rule: the final node is the visited node with the highest recorded stop probability.
    for r in &results {
        let best = r.record.stop_probs.iter().max_by(|a, b| a.1.total_cmp(b.1)).map(|(vp, _)| vp.clone());
        assert_eq!(r.record.path().last().cloned(), best, "{}", r.instr_id);
    }
    let report = evaluate(&f, TaskKind::R2r, &results);
    assert_eq!(report.items.len(), eps.len());
}

#[test]
fn the_last_allowed_step_ends_the_episode() {
    let f = fixture(TaskKind::R2r);
    let eps = episodes(TaskKind::R2r, 5);
    let cfg = AgentConfig { max_action_len: 2, ..config(Feedback::Teacher, EndRule::StayAtStop) };
    let results = f.agent(cfg).run(&eps, &mut |_| {}).expect("run");
    check_invariants(&f, &eps, &results, 2);
    let mut cut = 0;
    for r in &results {
        let last = r.record.steps.last().expect("a step");
        if last.action != 0 {
            // The teacher still wanted to move, but step max_action_len - 1 stops it where it is.
            assert_eq!(r.record.end, Some(sali_agent::EndReason::MaxLength), "{}", r.instr_id);
            assert_eq!(last.target, None);
            assert_eq!(r.record.legs.len(), 2, "{}", r.instr_id);
            cut += 1;
        }
    }
    assert!(cut > 0, "every annotated path was shorter than two actions");
}

#[test]
fn teacher_with_the_expert_reaches_every_goal() {
    let f = fixture(TaskKind::R2r);
    let eps = episodes(TaskKind::R2r, 5);
    let cfg = AgentConfig {
        snapshots: Some(sali_graph::ExportConfig::default()),
        ..config(Feedback::Teacher, EndRule::StayAtStop)
    };
    let results = f.agent(cfg).run(&eps, &mut |_| {}).expect("run");
    check_invariants(&f, &eps, &results, cfg.max_action_len);
    for (ep, r) in eps.iter().zip(&results) {
        // Each step's memory snapshot holds exactly the map's real nodes, in gmap order's set.
        for s in &r.record.steps {
            let snap = s.memory.as_ref().expect("snapshot asked for");
            let mut in_snap: Vec<&str> = snap.nodes.iter().map(|n| n.viewpoint.as_str()).collect();
            let mut in_map: Vec<&str> = s.gmap_vpids.iter().flatten().map(String::as_str).collect();
            in_snap.sort_unstable();
            in_map.sort_unstable();
            assert_eq!(in_snap, in_map, "{} step {}", ep.instr_id, s.t);
        }
        assert_eq!(r.record.path().last().map(String::as_str), ep.goal(), "{}", ep.instr_id);
        assert!(r.record.steps.iter().all(|s| s.expert == Some(s.action)), "{}", ep.instr_id);
    }
    let report = evaluate(&f, TaskKind::R2r, &results);
    assert_eq!(report.summary.sr, 1.0);
}

#[test]
fn sampling_is_deterministic_for_a_seed() {
    let f = fixture(TaskKind::R2r);
    let eps = episodes(TaskKind::R2r, 3);
    let run = |seed| {
        f.agent(config(Feedback::Sample { seed }, EndRule::BestStopProbability)).run(&eps, &mut |_| {}).expect("run")
    };
    let (a, b, c) = (run(7), run(7), run(8));
    check_invariants(&f, &eps, &a, 15);
    assert_eq!(a, b);
    // DUET's training rollouts stop as soon as the agent stands on the goal.
    for (ep, r) in eps.iter().zip(&a) {
        let at_goal = r.record.steps.iter().position(|s| Some(s.viewpoint.as_str()) == ep.goal());
        if let Some(k) = at_goal {
            assert_eq!(k + 1, r.record.steps.len(), "{}: went on past the goal", ep.instr_id);
            assert_eq!(r.record.steps[k].action, 0);
        }
    }
    let actions = |r: &[EpisodeResult]| {
        r.iter().map(|e| e.record.steps.iter().map(|s| s.action).collect::<Vec<_>>()).collect::<Vec<_>>()
    };
    assert_ne!(actions(&a), actions(&c), "seeds 7 and 8 drew the same actions");
}

#[test]
fn reverie_names_a_visible_object_at_the_final_node() {
    let f = fixture(TaskKind::Reverie);
    let eps = episodes(TaskKind::Reverie, 3);
    let results = f.agent(config(Feedback::Argmax, EndRule::BestStopProbability)).run(&eps, &mut |_| {}).expect("run");
    check_invariants(&f, &eps, &results, 15);
    let bboxes: BBoxesFile =
        serde_json::from_slice(&std::fs::read(world_dir().join("reverie/BBoxes.json")).expect("read")).expect("json");
    for r in &results {
        let last = r.record.path().last().cloned().expect("path");
        let seen = bboxes.get(&format!("{}_{last}", r.scan)).map(|m| m.len()).unwrap_or(0);
        match &r.record.pred_obj_id {
            Some(id) => assert!(bboxes[&format!("{}_{last}", r.scan)].contains_key(id), "{}: {id}", r.instr_id),
            None => assert_eq!(seen, 0, "{}: objects in view but none named", r.instr_id),
        }
    }
    let report = evaluate(&f, TaskKind::Reverie, &results);
    assert_eq!(report.items.len(), eps.len());
}

/// Claims the right width but returns a view short: the loop must refuse it by name.
struct Truncated<'a>(&'a SemanticHistogramFeatures);

impl FeatureSource for Truncated<'_> {
    fn dim(&self) -> usize {
        self.0.dim()
    }
    fn features(&self, scan: &str, viewpoint: &str) -> sali_agent::Result<Arc<ViewpointFeatures>> {
        let mut f = (*self.0.features(scan, viewpoint)?).clone();
        f.views.truncate(35 * f.dim);
        Ok(Arc::new(f))
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    let f = fixture(TaskKind::R2r);
    let good = episodes(TaskKind::R2r, 1);
    let agent = f.agent(config(Feedback::Argmax, EndRule::BestStopProbability));

    let mut bad = good.clone();
    bad[0].scan = "NoSuchScan".into();
    let err = agent.run(&bad, &mut |_| {}).expect_err("unknown scan");
    assert!(matches!(&err, AgentError::UnknownScan { scan, .. } if scan == "NoSuchScan"), "{err}");

    let mut bad = good.clone();
    bad[0].start = "nowhere".into();
    let err = agent.run(&bad, &mut |_| {}).expect_err("unknown viewpoint");
    assert!(matches!(&err, AgentError::UnknownViewpoint { viewpoint, .. } if viewpoint == "nowhere"), "{err}");

    let truncated = Truncated(&f.features);
    let agent = Agent { features: &truncated, ..f.agent(config(Feedback::Argmax, EndRule::BestStopProbability)) };
    let err = agent.run(&good, &mut |_| {}).expect_err("short features");
    assert!(
        matches!(&err, AgentError::FeatureShape { expected, got, .. } if *expected == 36 * DIM && *got == 35 * DIM),
        "{err}"
    );

    let mut no_goal = good.clone();
    no_goal[0].path.truncate(1);
    let agent = f.agent(config(Feedback::Teacher, EndRule::StayAtStop));
    let err = agent.run(&no_goal, &mut |_| {}).expect_err("teacher without goal");
    assert!(matches!(err, AgentError::MissingGoal { .. }), "{err}");

    let err = load_episodes(&world_dir(), TaskKind::R2r, "no_such_split").expect_err("no split");
    assert!(matches!(err, AgentError::NoEpisodes { .. }), "{err}");
}

/// SALI in the loop on the fixture world with tiny seeded models: the tree imagines at every step, the memory
/// keeps at most N̄ imagination nodes, γ reaches the records, the run is deterministic and a shared cache changes
/// nothing but the work done.
mod imagination {
    use super::*;
    use candle_nn::VarMap;
    use sali_agent::{ImaginationCache, ImaginationParts, MemoryMode, Policy};
    use sali_graph::{MemoryConfig, PruningConfig};
    use sali_imagine::{
        ImaginationModels, ImaginationTree, InpaintConfig, Inpainter, NmsConfig, ObjectWeights, RoomConfig,
        RoomRefinement, RoomTypeModel, SpadeConfig, SpadeGenerator, TreeConfig, WaypointConfig, WaypointModel,
        WaypointSource, trainable_vb,
    };
    use sali_policy::{SaliConfig, SaliPolicy, ViewEncoder, ViewEncoderConfig, ViewEncoderPretraining};

    const H: usize = 16;

    fn tree(steps: usize) -> ImaginationTree {
        let vm = VarMap::new();
        let vb = trainable_vb(&vm, 21, &Device::Cpu);
        let classes = sali_env::semantics::NUM_CLASSES;
        let inpaint = Inpainter::load(vb.pp("inpaint"), &InpaintConfig { classes, height: H, ..InpaintConfig::tiny() })
            .expect("inpaint");
        let spade = SpadeGenerator::load(vb.pp("spade"), &SpadeConfig { classes, height: H, ..SpadeConfig::tiny() })
            .expect("spade");
        let room = RoomTypeModel::load(vb.pp("room"), &RoomConfig { classes, height: H, ..RoomConfig::tiny(3) })
            .expect("room");
        let w: Vec<f32> = (0..3 * classes).map(|i| (i % 5) as f32 * 0.25).collect();
        let waypoint = WaypointModel::load(vb.pp("waypoint"), &WaypointConfig { height: H, ..WaypointConfig::tiny() })
            .expect("wp");
        let models = ImaginationModels {
            inpaint,
            room: Some((room, ObjectWeights::new(3, classes, w).expect("weights"))),
            spade,
            waypoint: Some(waypoint),
        };
        let cfg = TreeConfig {
            steps,
            history: 2,
            per_step_cap: 4,
            room: RoomRefinement::On,
            waypoints: WaypointSource::Model(NmsConfig::default()),
            seed: 3,
        };
        ImaginationTree::new(models, cfg).expect("tree")
    }

    fn encoder() -> ViewEncoder {
        let cfg = ViewEncoderConfig { feature_size: DIM, ..ViewEncoderConfig::tiny() };
        let w = Weights::from_tensors(ViewEncoderPretraining::init(&cfg, 5, &Device::Cpu).expect("init"), &Device::Cpu);
        ViewEncoder::load(w.root().pp("encoder"), &cfg).expect("encoder")
    }

    fn sali(f: &Fixture) -> SaliPolicy {
        // The same seed as the fixture's DUET: SaliPolicy loads DUET's keys first, so the DUET part is identical.
        SaliPolicy::load(Weights::random(11, 0.2, &Device::Cpu).root(), f.model.config(), SaliConfig::default())
            .expect("sali")
    }

    fn hybrid_config(mode: MemoryMode) -> AgentConfig {
        AgentConfig {
            memory_mode: mode,
            memory: MemoryConfig { pruning: PruningConfig { max_imagined: 4, ..PruningConfig::default() } },
            ..config(Feedback::Argmax, EndRule::BestStopProbability)
        }
    }

    fn run(
        f: &Fixture,
        model: Policy<'_>,
        parts: Option<ImaginationParts<'_>>,
        cfg: AgentConfig,
        eps: &[Episode],
    ) -> Vec<EpisodeResult> {
        Agent { model, imagination: parts, config: cfg, ..f.agent(cfg) }.run(eps, &mut |_| {}).expect("run")
    }

    #[test]
    fn hybrid_memory_imagines_and_reaches_the_policy() {
        let f = fixture(TaskKind::R2r);
        let eps: Vec<Episode> =
            load_episodes(&world_dir(), TaskKind::R2r, "val_unseen").expect("episodes")[..6].to_vec();
        let (tree2, encoder, policy) = (tree(2), encoder(), sali(&f));
        let views = ViewConfig { width: encoder.config().width, height: encoder.config().height, vfov_degrees: 60.0 };
        let parts = ImaginationParts { tree: &tree2, encoder: &encoder, views, cache: None };
        let cfg = hybrid_config(MemoryMode::Hybrid);
        let hybrid = run(&f, Policy::Sali(&policy), Some(parts), cfg, &eps);
        check_invariants(&f, &eps, &hybrid, cfg.max_action_len);
        let steps: Vec<&sali_agent::StepRecord> = hybrid.iter().flat_map(|r| &r.record.steps).collect();
        assert!(steps.iter().any(|s| s.imagined.nodes > 0), "no imagination node was ever kept");
        assert!(steps.iter().all(|s| s.imagined.nodes <= 4), "N̄ = 4 is a cap");
        assert!(
            steps.iter().filter(|s| s.imagined.nodes > 0).all(|s| s.gamma.is_some_and(|g| (0.0..=1.0).contains(&g)))
        );

        // Deterministic, and a shared cache changes the work, not the result.
        let cache = ImaginationCache::new();
        let cached = ImaginationParts { cache: Some(&cache), ..parts };
        assert_eq!(run(&f, Policy::Sali(&policy), Some(cached), cfg, &eps), hybrid);
        let first = cache.stats();
        assert!(first.trees > 0 && first.panoramas >= first.trees);
        assert_eq!(run(&f, Policy::Sali(&policy), Some(cached), cfg, &eps), hybrid);
        let second = cache.stats();
        assert_eq!(second.trees, first.trees, "the second run imagines nothing new");
        assert!(second.cache_hits > first.cache_hits);

        // Reality with the SALI policy is DUET's run exactly; imagination changes the decisions' logits.
        let reality = run(&f, Policy::Sali(&policy), Some(parts), hybrid_config(MemoryMode::Reality), &eps);
        let duet = run(&f, (&f.model).into(), None, config(Feedback::Argmax, EndRule::BestStopProbability), &eps);
        assert_eq!(reality, duet);
        assert_ne!(reality, hybrid);

        // Imagination only: navigable nodes carry imagined features; M = 1 keeps no node beyond them.
        let only = run(&f, Policy::Sali(&policy), Some(parts), hybrid_config(MemoryMode::Imagination), &eps);
        let only_steps: Vec<&sali_agent::StepRecord> = only.iter().flat_map(|r| &r.record.steps).collect();
        assert!(only_steps.iter().any(|s| s.imagined.merged > 0));
        let tree1 = tree(1);
        let one = ImaginationParts { tree: &tree1, ..parts };
        let m1 = run(&f, Policy::Sali(&policy), Some(one), hybrid_config(MemoryMode::Imagination), &eps);
        assert!(m1.iter().flat_map(|r| &r.record.steps).all(|s| s.imagined.nodes == 0));
    }

    #[test]
    fn imagination_runs_refuse_missing_parts() {
        let f = fixture(TaskKind::R2r);
        let eps = load_episodes(&world_dir(), TaskKind::R2r, "val_unseen").expect("episodes")[..1].to_vec();
        let (tree2, encoder, policy) = (tree(2), encoder(), sali(&f));
        let views = ViewConfig { width: encoder.config().width, height: encoder.config().height, vfov_degrees: 60.0 };
        let parts = ImaginationParts { tree: &tree2, encoder: &encoder, views, cache: None };
        let cfg = hybrid_config(MemoryMode::Hybrid);
        let err = |agent: Agent<'_>| agent.run(&eps, &mut |_| {}).expect_err("refused").to_string();
        let e = err(Agent { model: Policy::Sali(&policy), imagination: None, config: cfg, ..f.agent(cfg) });
        assert!(e.contains("needs the imagination models"), "{e}");
        let e = err(Agent { model: (&f.model).into(), imagination: Some(parts), config: cfg, ..f.agent(cfg) });
        assert!(e.contains("needs a SALI policy"), "{e}");
        let e = err(Agent {
            model: Policy::Sali(&policy),
            imagination: Some(parts),
            source: None,
            config: cfg,
            ..f.agent(cfg)
        });
        assert!(e.contains("panoramas"), "{e}");
        let wide = ImaginationParts { views: ViewConfig { width: 9, ..views }, ..parts };
        let e = err(Agent { model: Policy::Sali(&policy), imagination: Some(wide), config: cfg, ..f.agent(cfg) });
        assert!(e.contains("imagined views of 9x"), "{e}");
    }
}

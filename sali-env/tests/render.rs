//! Renderer geometry checked by hand, view/panorama consistency, and bad configurations.

mod common;

use sali_env::priors::RoomType;
use sali_env::semantics::class;
use sali_env::{
    EnvError, House, NUM_VIEWS, Object, PanoramaConfig, Rect, Room, Scene, Shape, ViewConfig, direction_in_world,
    nearest_view, panorama_pixel, view_angles,
};

/// One 4 × 6 m room, walls 0.1 m thick (inner faces at x = 0.05, 3.95 and y = 0.05, 5.95), ceiling 2.5 m, and a
/// sofa (instance 7) against the south wall: x ∈ [1.5, 2.5], y ∈ [0.05, 0.95], z ∈ [0, 0.9].
fn box_room() -> House {
    House {
        scan: "HandBuilt01".into(),
        seed: 0,
        bounds: Rect::new([0.0, 0.0], [4.0, 6.0]),
        ceiling_height: 2.5,
        wall_thickness: 0.1,
        rooms: vec![Room { id: 0, room_type: RoomType::LivingRoom, rect: Rect::new([0.0, 0.0], [4.0, 6.0]) }],
        doors: vec![],
        objects: vec![Object {
            instance: 7,
            name: "sofa".into(),
            category: 10,
            room: 0,
            shapes: vec![Shape::Box { min: [1.5, 0.05, 0.0], max: [2.5, 0.95, 0.9] }],
        }],
    }
}

const CAMERA: [f64; 3] = [2.0, 3.0, 1.5];

fn unit(d: [f64; 3]) -> [f32; 3] {
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    [(d[0] / n) as f32, (d[1] / n) as f32, (d[2] / n) as f32]
}

#[test]
fn rays_hit_walls_floor_ceiling_and_the_sofa_where_geometry_says() {
    let scene = Scene::new(&box_room());
    let o = [2.0f32, 3.0, 1.5];
    let ahead = scene.trace(o, [0.0, 1.0, 0.0]);
    assert!((ahead.depth - 2.95).abs() < 1e-4, "north wall at 2.95 m, got {}", ahead.depth);
    assert_eq!((ahead.semantic, ahead.instance), (class::WALL, 0));
    let east = scene.trace(o, [1.0, 0.0, 0.0]);
    assert!((east.depth - 1.95).abs() < 1e-4, "east wall at 1.95 m, got {}", east.depth);
    let down = scene.trace(o, [0.0, 0.0, -1.0]);
    assert!((down.depth - 1.5).abs() < 1e-5);
    assert_eq!(down.semantic, class::FLOOR);
    let up = scene.trace(o, [0.0, 0.0, 1.0]);
    assert!((up.depth - 1.0).abs() < 1e-5);
    assert_eq!(up.semantic, class::CEILING);
    // Towards the sofa's front face (y = 0.95): from y = 3 along (0, -2.5, -1.05) the face is reached at
    // s = 2.05 / 2.5 = 0.82 of that vector, at height 1.5 - 0.82 * 1.05 = 0.639 m (inside 0..0.9).
    let sofa = scene.trace(o, unit([0.0, -2.5, -1.05]));
    let expected = 0.82 * (2.5f64 * 2.5 + 1.05 * 1.05).sqrt();
    assert!((f64::from(sofa.depth) - expected).abs() < 1e-4, "sofa at {expected}, got {}", sofa.depth);
    assert_eq!((sofa.semantic, sofa.instance), (10, 7));
    // Over the sofa's top, the ray finds the south wall behind it.
    let over = scene.trace(o, unit([0.0, -2.95, -0.2]));
    assert_eq!(over.semantic, class::WALL);
}

#[test]
fn panorama_pixels_follow_the_design_layout() {
    let scene = Scene::new(&box_room());
    let h = 64;
    let pano = scene.render_panorama(CAMERA, &PanoramaConfig { height: h }).unwrap();
    let w = 2 * h;
    assert_eq!((pano.width, pano.height, pano.rgb.len(), pano.depth.len()), (w, h, 3 * w * h, w * h));
    // Centre column, just above the horizon: heading θ(64) = 2π·64.5/128 − π, polar ε(31) = π·31.5/64.
    let theta = std::f64::consts::TAU * 64.5 / w as f64 - std::f64::consts::PI;
    let polar = std::f64::consts::PI * 31.5 / h as f64;
    let expected = 2.95 / (polar.sin() * theta.cos());
    let k = pano.index(31, 64);
    assert!((f64::from(pano.depth[k]) - expected).abs() < 1e-3, "{} vs {expected}", pano.depth[k]);
    assert_eq!(pano.semantic[k], class::WALL);
    // Row 0 looks up at the ceiling, the last row down at the floor, 1.5 m below.
    assert!(pano.semantic[pano.index(0, 10)..pano.index(1, 0)].iter().all(|&s| s == class::CEILING));
    assert!(pano.semantic[pano.index(h - 1, 0)..].iter().all(|&s| s == class::FLOOR));
    let below = pano.index(h - 1, 5);
    assert!(
        (f64::from(pano.depth[below]) - 1.5 / (std::f64::consts::PI * (h as f64 - 0.5) / h as f64).cos().abs()).abs()
            < 1e-3
    );
    // Heading π (the first column) below the horizon: the sofa.
    let v = ((std::f64::consts::FRAC_PI_2 + (1.05f64 / 2.5).atan()) / std::f64::consts::PI * h as f64) as usize;
    assert_eq!(pano.instance[pano.index(v, 0)], 7);
    // Not flat: texture and shading vary over the floor.
    let floor: Vec<u8> = (0..w).map(|u| pano.rgb[3 * pano.index(h - 4, u)]).collect();
    let (lo, hi) = (floor.iter().min().unwrap(), floor.iter().max().unwrap());
    assert!(hi - lo > 10, "floor red channel spans only {lo}..{hi}");
}

#[test]
fn views_agree_with_the_panorama() {
    let world = common::small_world();
    let h = &world.houses[0];
    let scene = Scene::new(&h.house);
    let camera = h.graph.viewpoints[0].position;
    let pano = scene.render_panorama(camera, &PanoramaConfig { height: 256 }).unwrap();
    let config = ViewConfig { width: 64, height: 48, vfov_degrees: 60.0 };
    let views = scene.render_views(camera, &config).unwrap();
    assert_eq!(views.len(), NUM_VIEWS);
    let focal = 24.0 / (30f64.to_radians()).tan();
    let (mut same, mut total, mut close) = (0usize, 0usize, 0usize);
    for (index, view) in views.iter().enumerate() {
        let (heading, elevation) = view_angles(index);
        let forward = direction_in_world(heading, elevation);
        let right = [heading.cos(), -heading.sin(), 0.0];
        let up = [-heading.sin() * elevation.sin(), -heading.cos() * elevation.sin(), elevation.cos()];
        for y in 0..config.height {
            for x in 0..config.width {
                let a = (x as f64 + 0.5 - 32.0) / focal;
                let b = (y as f64 + 0.5 - 24.0) / focal;
                let d: [f64; 3] = std::array::from_fn(|k| forward[k] + a * right[k] - b * up[k]);
                let k = panorama_pixel(&pano, d);
                let j = view.index(y, x);
                total += 1;
                if view.semantic[j] == pano.semantic[k] {
                    same += 1;
                    if (view.depth[j] - pano.depth[k]).abs() <= 0.03 * view.depth[j].max(0.5) {
                        close += 1;
                    }
                }
            }
        }
    }
    assert!(same as f64 > 0.95 * total as f64, "semantics agree on {same} of {total}");
    assert!(close as f64 > 0.9 * total as f64, "depth agrees on {close} of {total}");
    // The centre of view (h, e=0) looks exactly along heading 30°·h at the horizon.
    for hdx in 0..12 {
        assert_eq!(nearest_view(hdx as f64 * 30f64.to_radians(), 0.0), 12 + hdx);
    }
}

#[test]
fn view_indices_round_trip() {
    for i in 0..NUM_VIEWS {
        let (h, e) = view_angles(i);
        assert_eq!(nearest_view(h, e), i);
        assert_eq!(nearest_view(h + 0.2, e - 0.2), i, "small offsets keep view {i}");
    }
    assert_eq!(nearest_view(-0.1, 0.0), 12);
    assert_eq!(nearest_view(0.0, 1.5), 24);
}

#[test]
fn bad_configurations_are_errors() {
    let scene = Scene::new(&box_room());
    assert!(matches!(
        scene.render_panorama(CAMERA, &PanoramaConfig { height: 0 }),
        Err(EnvError::InvalidConfig { .. })
    ));
    assert!(matches!(
        scene.render_panorama([f64::NAN, 0.0, 1.5], &PanoramaConfig::default()),
        Err(EnvError::InvalidConfig { .. })
    ));
    let bad_view = ViewConfig { width: 10, height: 10, vfov_degrees: 0.0 };
    assert!(matches!(scene.render_view(CAMERA, 0.0, 0.0, &bad_view), Err(EnvError::InvalidConfig { .. })));
    assert!(matches!(
        scene.render_view(CAMERA, f64::INFINITY, 0.0, &ViewConfig::default()),
        Err(EnvError::InvalidConfig { .. })
    ));
}

#[test]
fn column_panorama_equals_per_ray_tracing() {
    let world = common::small_world();
    for h in &world.houses[..2] {
        let scene = Scene::new(&h.house);
        for vp in h.graph.viewpoints.iter().step_by(5) {
            let camera = vp.position;
            let pano = scene.render_panorama(camera, &PanoramaConfig { height: 48 }).unwrap();
            let origin = [camera[0] as f32, camera[1] as f32, camera[2] as f32];
            let (mut same, mut max_depth_diff) = (0usize, 0.0f32);
            for v in 0..pano.height {
                for u in 0..pano.width {
                    let theta = std::f64::consts::TAU * (u as f64 + 0.5) / pano.width as f64 - std::f64::consts::PI;
                    let polar = std::f64::consts::PI * (v as f64 + 0.5) / pano.height as f64;
                    let d = [polar.sin() * theta.sin(), polar.sin() * theta.cos(), polar.cos()];
                    let ray = scene.trace(origin, [d[0] as f32, d[1] as f32, d[2] as f32]);
                    let k = pano.index(v, u);
                    if (ray.semantic, ray.instance) == (pano.semantic[k], pano.instance[k]) {
                        same += 1;
                        max_depth_diff = max_depth_diff.max((ray.depth - pano.depth[k]).abs());
                    }
                }
            }
            let n = pano.width * pano.height;
            assert!(same as f64 >= 0.998 * n as f64, "{}: {same} of {n} pixels agree", vp.id);
            assert!(max_depth_diff < 1e-3, "{}: depth differs by {max_depth_diff}", vp.id);
        }
    }
}
